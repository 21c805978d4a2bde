"""Datasets: logically synchronized episodes (LeRobot v3 layout) and chain-of-thought traces."""
