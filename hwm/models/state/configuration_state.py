"""Configuration of the logical state estimator.

``StateConfig``: what rebuilding the estimator needs; ``StateTrainingConfig``: the training of the tiny
classifier. The size of the φ tokens it reads (``feature_tokens`` x ``feature_dim``) comes from the feature
cache at training time and is stored under ``derived`` in ``config.json``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

from hwm.configs import Checked, fraction, positive, ranged, seed_field
from hwm.errors import HwmError
from hwm.models.common.presets import check_unique_fields, pick_parts, pick_preset
from hwm.models.vwm.text_vwm import check_symbols


@dataclass
class StateConfig(Checked):
    type: ClassVar[str] = "state_estimator"

    backbone: str = "tiny"
    """"tiny": a small classifier on frozen φ tokens; "vlm": a local vision-language model prompted one-shot."""
    pretrained_path: str | None = None
    """Local folder of the vision-language model (the paper: Qwen3-VL-2B); nothing is downloaded."""
    encoder_path: str | None = None
    """The frozen φ the classifier reads, to estimate from raw images (a caller may pass another path)."""
    cameras: list[str] = field(default_factory=lambda: ["observation.images.agentview",
                                                        "observation.images.wrist"])
    """Cameras whose φ tokens the classifier reads."""
    state_dim: int = ranged(5, lo=1)
    """Size of the robot state q (observation.state)."""
    symbols: str = "builtin"
    """The names its symbol vocabulary and its atoms (the label space) cover: "builtin" (the built-in task suite)
    or "libero" (also LIBERO's tasks: their objects, the stove's turned-on / turn-on)."""
    hidden_size: int = ranged(128, lo=1)
    """Width of the classifier's transformer."""
    num_layers: int = ranged(2, lo=1)
    """Transformer layers over the image tokens and q."""
    num_heads: int = ranged(4, lo=1)
    """Attention heads (also of the atom queries' cross-attention)."""
    dropout: float = fraction(0.1, hi_open=True)
    """Dropout in the transformer and the cross-attention."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.backbone not in ("tiny", "vlm"):
            raise HwmError(f"state estimator backbone must be 'tiny' or 'vlm', got {self.backbone!r}")
        check_symbols(self.symbols)
        if self.backbone == "vlm" and not self.pretrained_path:
            raise HwmError("the vlm state estimator needs pretrained_path (a local Qwen-VL folder)")


@dataclass
class StateTrainingConfig(Checked):
    steps: int = ranged(3000, lo=0)
    """Optimizer steps (0 for the vlm backbone, which is prompted, not trained)."""
    batch_size: int = ranged(64, lo=1)
    """Frames per step."""
    lr: float = positive(1e-3)
    """Peak learning rate (AdamW, cosine decay)."""
    warmup_steps: int = ranged(100, lo=0)
    """Linear warm-up steps of the learning rate."""
    frame_stride: int = ranged(2, lo=1)
    """Train on every n-th frame (plus every subtask-boundary frame)."""
    seed: int = seed_field(0)
    """Seed of the batch order."""


CLASSES: dict[str, type] = {"model": StateConfig, "training": StateTrainingConfig}
check_unique_fields(CLASSES)
DERIVED = ("feature_dim", "feature_tokens")  # of the φ features it was trained on
REMOVED: dict[str, Any] = {"max_new_tokens": 128}  # never read: the vlm estimator takes it as an argument

PRESETS: dict[str, dict[str, Any]] = {
    "micro": {"model": StateConfig(hidden_size=32, num_layers=1, num_heads=2),
              "training": StateTrainingConfig(steps=40, batch_size=8, warmup_steps=2)},
    "tiny": {"model": StateConfig(), "training": StateTrainingConfig()},
    "paper": {"model": StateConfig(backbone="vlm", pretrained_path="/path/to/Qwen3-VL-2B-Instruct"),
              "training": StateTrainingConfig()},
}
PRESET_NAMES = tuple(PRESETS)


def config_parts(preset: str = "tiny", **overrides: Any) -> dict[str, Any]:
    """The config parts of a preset, each override routed to the part that has the field."""
    return pick_parts(PRESETS, preset, overrides, "state estimator")


def preset(name: str, **overrides: Any) -> StateConfig:
    """The model config of a preset (overrides: model fields only)."""
    return pick_preset({k: v["model"] for k, v in PRESETS.items()}, name, overrides, "state estimator")
