"""Guided VLA (issue #7): understanding, goal and action experts sharing one attention per layer,
flow matching over action chunks, and a subtask-completion head. See ``modeling_vla``."""
