"""Configuration of the pixel-level visual world model (the paper's image-generation ablation row).

``PixelConfig``: what rebuilding the generator needs; ``PixelTrainingConfig``: its L1 regression training.
It has no run-time options (one deterministic forward per query).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

from hwm.configs import Checked, bounds, fraction, positive, ranged, seed_field
from hwm.models.common.presets import check_unique_fields, pick_parts, pick_preset


@dataclass
class PixelConfig(Checked):
    type: ClassVar[str] = "vwm_pixel"

    image_size: int = ranged(128, lo=1)
    """Pixels per side of the goal camera's images it reads and generates."""
    channels: list[int] = field(default_factory=lambda: [24, 48, 96], metadata=bounds(lo=1))
    """Channels of the U-Net's levels (each further level halves the resolution)."""
    cond_dim: int = ranged(128, lo=1)
    """Width of the condition (text of a_{m+1} and X_{m+1}, and q) that FiLM-modulates every block."""
    state_dim: int = ranged(5, lo=1)
    """Size of the robot state q (observation.state)."""
    max_text_tokens: int = ranged(96, lo=1)
    """Symbol tokens kept of the text of a_{m+1} and X_{m+1}."""
    goal_camera: str = "observation.images.agentview"
    """The camera whose subgoal image is generated (and whose φ is then f_pred)."""


@dataclass
class PixelTrainingConfig(Checked):
    steps: int = ranged(3000, lo=1)
    """Optimizer steps."""
    batch_size: int = ranged(32, lo=1)
    """Subtask samples per step."""
    lr: float = positive(2e-3)
    """Peak learning rate (AdamW, cosine decay)."""
    warmup_steps: int = ranged(100, lo=0)
    """Linear warm-up steps of the learning rate."""
    first_frame_fraction: float = fraction(0.5)
    """Share of samples whose obs is the subtask's first frame (the query time); the rest any frame before the goal."""
    seed: int = seed_field(0)
    """Seed of the batch sampling."""


CLASSES: dict[str, type] = {"model": PixelConfig, "training": PixelTrainingConfig}
check_unique_fields(CLASSES)
DERIVED = ("vocab_size",)  # the symbol vocabulary
REMOVED: dict[str, Any] = {}

PRESETS: dict[str, dict[str, Any]] = {
    "micro": {"model": PixelConfig(image_size=32, channels=[8, 16, 16], cond_dim=16),
              "training": PixelTrainingConfig(steps=30, batch_size=4, warmup_steps=2)},
    "tiny": {"model": PixelConfig(), "training": PixelTrainingConfig()},
}
PRESET_NAMES = tuple(PRESETS)


def config_parts(preset: str = "tiny", **overrides: Any) -> dict[str, Any]:
    """The config parts of a preset, each override routed to the part that has the field."""
    return pick_parts(PRESETS, preset, overrides, "pixel-vwm")


def preset(name: str, **overrides: Any) -> PixelConfig:
    """The model config of a preset (overrides: model fields only)."""
    return pick_preset({k: v["model"] for k, v in PRESETS.items()}, name, overrides, "pixel-vwm")
