"""Configuration of the visual world model (understanding + prediction experts, flow matching in φ space).

``VwmConfig``: what rebuilding the network needs; ``VwmTrainingConfig``: losses and sampling;
``VwmInferenceConfig``: how a query samples. The φ token size (``feature_tokens`` x ``feature_dim``, from the
feature cache) and the symbol vocabulary size are stored under ``derived`` in ``config.json``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

from hwm.configs import Checked, fraction, positive, ranged, seed_field
from hwm.errors import HwmError
from hwm.models.common.presets import check_unique_fields, pick_parts, pick_preset
from hwm.models.vwm.text_vwm import check_symbols


@dataclass
class VwmConfig(Checked):
    type: ClassVar[str] = "vwm"

    backbone: str = "tiny"
    """"tiny": random-init Gemma experts; "pretrained": the understanding expert is a local PaliGemma's Gemma."""
    pretrained_path: str | None = None
    """Local PaliGemma folder of the pretrained backbone (the paper); nothing is downloaded."""
    hidden_size: int = ranged(128, lo=1)
    """Width of the understanding expert."""
    pred_hidden_size: int = ranged(128, lo=1)
    """Width of the prediction expert."""
    num_layers: int = ranged(4, lo=1)
    """Layers of each expert (shared attention needs the same depth)."""
    num_heads: int = ranged(4, lo=1)
    """Attention heads of each expert."""
    num_kv_heads: int = ranged(1, lo=1)
    """Key/value heads of each expert (divides num_heads)."""
    head_dim: int = ranged(32, lo=1)
    """Width of one attention head (the same in both experts)."""
    intermediate_size: int = ranged(256, lo=1)
    """MLP width of the understanding expert."""
    pred_intermediate_size: int = ranged(256, lo=1)
    """MLP width of the prediction expert."""
    obs_cameras: list[str] = field(default_factory=lambda: ["observation.images.agentview",
                                                            "observation.images.wrist"])
    """Cameras whose φ tokens of obs_m the understanding expert reads."""
    obs_pool: int = ranged(2, lo=1)
    """Average-pool obs tokens over pool x pool patches for the understanding expert (fewer tokens, cheaper)."""
    goal_camera: str = "observation.images.agentview"
    """The camera whose keyframe's φ is f_goal; the flow predicts its change f_goal - f_obs."""
    state_dim: int = ranged(5, lo=1)
    """Size of the robot state q (observation.state)."""
    symbols: str = "builtin"
    """The names its symbol vocabulary covers: "builtin" (the built-in task suite) or "libero" (also LIBERO's
    tasks: their objects, the stove's turned-on / turn-on)."""
    max_text_tokens: int = ranged(96, lo=1)
    """Symbol tokens kept of the text of a_{m+1} and X_{m+1}."""
    grounding_scale: float = positive(0.1)
    """Metres per unit of the grounding head's output (where a_{m+1}'s first argument is, from the gripper)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.backbone not in ("tiny", "pretrained"):
            raise HwmError(f"vwm backbone must be 'tiny' or 'pretrained', got {self.backbone!r}")
        check_symbols(self.symbols)
        if self.backbone == "pretrained" and not self.pretrained_path:
            raise HwmError("the pretrained vwm backbone needs pretrained_path (a local PaliGemma folder)")
        if self.num_heads % self.num_kv_heads:
            raise HwmError("num_heads must be a multiple of num_kv_heads")
        if self.goal_camera not in self.obs_cameras:
            raise HwmError(f"goal_camera {self.goal_camera!r} is not one of obs_cameras {self.obs_cameras}")


@dataclass
class VwmTrainingConfig(Checked):
    swd_weight: float = ranged(1.0, lo=0)
    """Weight of the sliced Wasserstein distance between the one-step estimate and f_goal."""
    flow_weight: float = ranged(1.0, lo=0)
    """Weight of the flow-matching MSE on the velocity."""
    swd_projections: int = ranged(64, lo=1)
    """Random 1-D projections of the sliced Wasserstein distance."""
    change_weight: float = ranged(2.0, lo=0)
    """Flow MSE weight of a goal token: 1 + change_weight x its residual's norm / the mean (0: plain MSE); without
    it the model under-drew the change where the gripper goes (docs/vwm.md)."""
    grounding_weight: float = ranged(1.0, lo=0)
    """Weight of the grounding and locate losses (where a_{m+1}'s object is, in metres and as a token cell)."""
    steps: int = ranged(4000, lo=1)
    """Optimizer steps."""
    batch_size: int = ranged(64, lo=1)
    """Subtask samples per step."""
    lr: float = positive(1e-3)
    """Peak learning rate (AdamW, cosine decay)."""
    warmup_steps: int = ranged(100, lo=0)
    """Linear warm-up steps of the learning rate."""
    first_frame_fraction: float = fraction(0.5)
    """Share of samples whose obs is the subtask's first frame (the query time); the rest any frame before the goal."""
    seed: int = seed_field(0)
    """Seed of the batch sampling."""
    init_from: str | None = None
    """A saved visual world model (its folder) whose weights and feature statistics the training starts from (a
    fine-tune on more data); its config must be this one's. None: random initial weights."""


@dataclass
class VwmInferenceConfig(Checked):
    flow_steps: int = ranged(10, lo=1)
    """Euler steps from noise to f_pred per query."""


CLASSES: dict[str, type] = {"model": VwmConfig, "training": VwmTrainingConfig, "inference": VwmInferenceConfig}
check_unique_fields(CLASSES)
DERIVED = ("feature_dim", "feature_tokens", "vocab_size")  # φ token size of the feature cache; symbol vocabulary
# Options whose other value no preset or shipped checkpoint used; the code of that value is gone.
REMOVED: dict[str, Any] = {"predict_residual": True, "target_hint": True}
# Flat configs saved before an option existed lack its key; they held these values (refused or defaults).
ABSENT = {"change_weight": 0.0, "grounding_weight": 0.0, "target_hint": False}

PRESETS: dict[str, dict[str, Any]] = {
    "micro": {"model": VwmConfig(hidden_size=32, pred_hidden_size=32, num_layers=2, num_heads=2, num_kv_heads=1,
                                 head_dim=16, intermediate_size=64, pred_intermediate_size=64),
              "training": VwmTrainingConfig(steps=60, batch_size=8, warmup_steps=5, swd_projections=16),
              "inference": VwmInferenceConfig(flow_steps=4)},
    "tiny": {"model": VwmConfig(), "training": VwmTrainingConfig(), "inference": VwmInferenceConfig()},
    # The paper: PaliGemma (Gemma-2B: 18 layers, 8 heads, 1 KV head, head_dim 256) + SigLIP-so400m
    # features (256 x 1152); prediction head 2048 -> 4096 -> features; 100k steps.
    "paper": {"model": VwmConfig(backbone="pretrained", pretrained_path="/path/to/paligemma-3b-pt-224",
                                 hidden_size=2048, pred_hidden_size=2048, num_layers=18, num_heads=8, num_kv_heads=1,
                                 head_dim=256, intermediate_size=16384, pred_intermediate_size=4096, obs_pool=1),
              "training": VwmTrainingConfig(steps=100_000, batch_size=32, lr=5e-5, warmup_steps=1000,
                                            change_weight=0.0),
              "inference": VwmInferenceConfig()},
}
PRESET_NAMES = tuple(PRESETS)


def config_parts(preset: str = "tiny", **overrides: Any) -> dict[str, Any]:
    """The config parts of a preset, each override routed to the part that has the field."""
    return pick_parts(PRESETS, preset, overrides, "vwm")


def preset(name: str, **overrides: Any) -> VwmConfig:
    """The model config of a preset (overrides: model fields only)."""
    return pick_preset({k: v["model"] for k, v in PRESETS.items()}, name, overrides, "vwm")
