"""Learned components: logical world model (lwm), visual world model (vwm), guided VLA (vla)."""
