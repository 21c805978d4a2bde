"""Logical state estimation from images: X_0 for the logical world model at run time (docs/architecture.md)."""
