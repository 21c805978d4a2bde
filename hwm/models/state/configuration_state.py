"""Configuration of the logical state estimator."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from hwm.errors import HwmError
from hwm.models.common.presets import pick_preset


@dataclass
class StateConfig:
    type: ClassVar[str] = "state_estimator"
    format_version: ClassVar[int] = 1

    # "tiny": a small classifier on frozen φ tokens; "vlm": a local vision-language model (the paper:
    # Qwen3-VL-2B) prompted one-shot, see vlm_state.py.
    backbone: str = "tiny"
    pretrained_path: str | None = None
    encoder_path: str = "runs/encoder/tiny/model"  # φ, for estimating from raw images
    cameras: list[str] = field(default_factory=lambda: ["observation.images.agentview",
                                                        "observation.images.wrist"])
    feature_dim: int = 128
    feature_tokens: int = 64
    state_dim: int = 5
    hidden_size: int = 128
    num_layers: int = 2
    num_heads: int = 4
    dropout: float = 0.1
    # Training (tiny)
    steps: int = 3000
    batch_size: int = 64
    lr: float = 1e-3
    warmup_steps: int = 100
    frame_stride: int = 2
    seed: int = 0
    max_new_tokens: int = 128  # vlm

    def __post_init__(self) -> None:
        if self.backbone not in ("tiny", "vlm"):
            raise HwmError(f"state estimator backbone must be 'tiny' or 'vlm', got {self.backbone!r}")
        if self.backbone == "vlm" and not self.pretrained_path:
            raise HwmError("the vlm state estimator needs pretrained_path (a local Qwen-VL folder)")


PRESETS: dict[str, StateConfig] = {
    "micro": StateConfig(feature_dim=32, feature_tokens=16, hidden_size=32, num_layers=1, num_heads=2, steps=40,
                         batch_size=8, warmup_steps=2),
    "tiny": StateConfig(),
    "paper": StateConfig(backbone="vlm", pretrained_path="/path/to/Qwen3-VL-2B-Instruct"),
}


def preset(name: str, **overrides) -> StateConfig:
    return pick_preset(PRESETS, name, overrides, "state estimator")
