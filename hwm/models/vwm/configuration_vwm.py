"""Configuration of the visual world model (understanding + prediction experts, flow matching in φ space)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from hwm.errors import HwmError
from hwm.models.common.presets import pick_preset


@dataclass
class VwmConfig:
    type: ClassVar[str] = "vwm"
    format_version: ClassVar[int] = 1

    # Backbones. "tiny": random-init transformers Gemma experts; "pretrained": the understanding expert is
    # the Gemma language model of a local PaliGemma checkpoint (the paper), the prediction expert a
    # random-init Gemma of the same depth / heads / head_dim (shared attention needs them equal).
    backbone: str = "tiny"
    pretrained_path: str | None = None
    hidden_size: int = 128  # understanding expert
    pred_hidden_size: int = 128  # prediction expert
    num_layers: int = 4
    num_heads: int = 4
    num_kv_heads: int = 1
    head_dim: int = 32
    intermediate_size: int = 256
    pred_intermediate_size: int = 256
    # Inputs: φ tokens (N x feature_dim per camera) of obs_m, pooled over pool x pool patches for the
    # understanding expert (fewer tokens, cheaper; the residual below keeps the full resolution).
    feature_dim: int = 128
    feature_tokens: int = 64
    obs_cameras: list[str] = field(default_factory=lambda: ["observation.images.agentview",
                                                            "observation.images.wrist"])
    obs_pool: int = 2
    goal_camera: str = "observation.images.agentview"  # f_goal = φ(this camera's keyframe)
    state_dim: int = 5
    vocab_size: int = 0  # set from the symbol tokenizer
    max_text_tokens: int = 96
    # Predict f_goal - f_obs (of the goal camera) instead of f_goal: most of the scene does not move
    # during one subtask, so the flow only has to produce the change.
    predict_residual: bool = True
    flow_steps: int = 10
    # Loss: w_swd * SWD(f̂_goal, f_goal) + w_flow * flow-matching MSE (see modeling_vwm.VisualWorldModel.loss).
    swd_weight: float = 1.0
    flow_weight: float = 1.0
    swd_projections: int = 64
    # Flow MSE weight of a goal token: 1 + change_weight x (its residual's norm / the mean over the tokens).
    # Session 5's model under-drew the change where the gripper goes (a pick's goal retrieved as obs_m, also
    # on training episodes); 0 = plain MSE (models saved before it existed).
    change_weight: float = 0.0
    # Grounding head: an MLP on the understanding expert's q token regresses where a_{m+1}'s first
    # argument is relative to the gripper (dataset column logic.target_position, in grounding_scale
    # metres), so the prefix locates the named object the goal image must show moved. 0 = no head
    # (models saved before it existed load with 0).
    grounding_weight: float = 0.0
    grounding_scale: float = 0.1
    # Target hint: the locate head's map (softmax over the goal camera's pooled obs tokens: which cell holds
    # a_{m+1}'s object) is upsampled to the goal grid and added to each prediction-expert token as
    # p(cell) x a learned vector, so the tokens where the subgoal must change know it. Needs the grounding
    # head; used when querying too. False for models saved before it existed.
    target_hint: bool = False
    # Training
    steps: int = 4000
    batch_size: int = 64
    lr: float = 1e-3
    warmup_steps: int = 100
    first_frame_fraction: float = 0.5  # samples whose obs is the subtask's first frame (the query time)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.backbone not in ("tiny", "pretrained"):
            raise HwmError(f"vwm backbone must be 'tiny' or 'pretrained', got {self.backbone!r}")
        if self.backbone == "pretrained" and not self.pretrained_path:
            raise HwmError("the pretrained vwm backbone needs pretrained_path (a local PaliGemma folder)")
        if self.target_hint and self.grounding_weight <= 0:
            raise HwmError("target_hint needs the locate head: set grounding_weight > 0")
        if self.num_heads % self.num_kv_heads:
            raise HwmError("num_heads must be a multiple of num_kv_heads")
        grid = round(self.feature_tokens ** 0.5)
        if grid * grid != self.feature_tokens or grid % self.obs_pool:
            raise HwmError(f"feature_tokens {self.feature_tokens} must be a square grid divisible by obs_pool")


PRESETS: dict[str, VwmConfig] = {
    "micro": VwmConfig(hidden_size=32, pred_hidden_size=32, num_layers=2, num_heads=2, num_kv_heads=1,
                       head_dim=16, intermediate_size=64, pred_intermediate_size=64, feature_dim=32,
                       feature_tokens=16, steps=60, batch_size=8, warmup_steps=5, flow_steps=4,
                       swd_projections=16, grounding_weight=1.0, target_hint=True, change_weight=2.0),
    "tiny": VwmConfig(grounding_weight=1.0, target_hint=True, change_weight=2.0),
    # The paper: PaliGemma (Gemma-2B: 18 layers, 8 heads, 1 KV head, head_dim 256) + SigLIP-so400m
    # features (256 x 1152); prediction head 2048 -> 4096 -> features; 100k steps.
    "paper": VwmConfig(backbone="pretrained", pretrained_path="/path/to/paligemma-3b-pt-224",
                       hidden_size=2048, pred_hidden_size=2048, num_layers=18, num_heads=8, num_kv_heads=1,
                       head_dim=256, intermediate_size=16384, pred_intermediate_size=4096, feature_dim=1152,
                       feature_tokens=256, obs_pool=1, steps=100_000, batch_size=32, lr=5e-5, warmup_steps=1000,
                       grounding_weight=1.0, target_hint=True),
}


def preset(name: str, **overrides) -> VwmConfig:
    return pick_preset(PRESETS, name, overrides, "vwm")
