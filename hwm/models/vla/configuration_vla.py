"""Configuration of the guided VLA policy: the network (``VlaConfig``), its training (``VlaTrainingConfig``)
and how a trained policy acts (``VlaInferenceConfig``); ``VlaDerived`` holds what training computed from
the data (vocabulary, camera geometry, the frozen encoder's token shape), stored in the checkpoint.

One network class serves the four variants of the paper's comparison (Table 1):

- ``unguided``: the full task instruction, no goal expert, trained on whole episodes (the pi0.5 row);
- ``language``: the current subtask as an instruction sentence, no goal expert (LLM-guided);
- ``logic``: the canonical logical action a_{m+1}, no goal expert (logic-guided);
- ``hwm``: a_{m+1} plus the goal expert over the latent subgoal f^{m+1} (H-WM).

Every field's one-line doc is the string under it; ``hwm config show vla`` prints them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hwm.configs import Checked, bounds, fraction, positive, ranged, seed_field
from hwm.errors import HwmError
from hwm.models.common.presets import check_unique_fields, pick_parts, pick_preset

VARIANTS = ("unguided", "language", "logic", "hwm")
IMAGE_TOKENIZERS = ("conv", "phi")
PRESET_NAMES = ("micro", "tiny", "paper")
TYPE = "vla"
# Options earlier versions had, with the value that meant "off": a format-1 checkpoint holding that value
# still loads; one trained with the option on is refused (docs/what-we-tried.md has what each did).
REMOVED_OPTIONS: dict[str, Any] = {
    "goal_delta": False, "goal_destination": False, "destination_lr_scale": 10.0, "destination_input": "head",
    "destination_noise": 0.015, "destination_action": False, "goal_pred_mix": 0.0, "vwm_path": None,
    "place_target": "object", "action_samples": 1, "noise_scale": 1.0, "fixed_noise": False, "data_weights": None,
    "time_conditioning": "concat", "goal_noise": 0.0, "temporal_ensemble": None,
}
DERIVED_FIELDS = ("vocab", "camera_geometry", "goal_dim", "goal_tokens", "encoder_path")


@dataclass
class VlaConfig(Checked):
    """The network: everything rebuilding it needs besides :class:`VlaDerived`."""

    variant: str = "hwm"
    """What conditions the policy: unguided | language | logic | hwm (see the module doc)."""
    backbone: str = "tiny"
    """tiny: random-init Gemma experts; paligemma: the understanding expert from a local PaliGemma."""
    pretrained_path: str | None = None
    """Local PaliGemma folder for backbone=paligemma (nothing is downloaded)."""
    num_layers: int = ranged(4, lo=1)
    """Transformer layers of every expert (the experts share one attention per layer)."""
    num_heads: int = ranged(4, lo=1)
    """Attention heads per layer, shared by the experts."""
    num_kv_heads: int = ranged(4, lo=1)
    """Key/value heads (grouped-query attention when fewer than num_heads)."""
    head_dim: int = ranged(32, lo=1)
    """Width of one attention head."""
    width_understanding: int = ranged(128, lo=1)
    """Hidden width of the understanding expert (images, state, text, [CLS])."""
    width_goal: int = ranged(128, lo=1)
    """Hidden width of the goal expert (the subgoal's phi tokens; hwm variant)."""
    width_action: int = ranged(128, lo=1)
    """Hidden width of the action expert (the noisy action chunk)."""
    mlp_understanding: int = ranged(256, lo=1)
    """MLP width of the understanding expert."""
    mlp_goal: int = ranged(256, lo=1)
    """MLP width of the goal expert."""
    mlp_action: int = ranged(256, lo=1)
    """MLP width of the action expert."""
    image_tokenizer: str = "conv"
    """conv: a small trainable CNN on raw pixels; phi: the frozen encoder's patch tokens, projected."""
    image_size: int = ranged(64, lo=1)
    """Pixels per side the conv tokenizer sees (frames are resized to it)."""
    conv_channels: list[int] = field(default_factory=lambda: [32, 64, 96], metadata=bounds(lo=1))
    """Channels of the conv tokenizer's blocks: three stride-2 blocks, then one more at the last width."""
    image_grid: int = ranged(4, lo=1)
    """Conv tokens per camera = image_grid^2, plus one spatial-softmax keypoint token."""
    keypoints: int = ranged(16, lo=1)
    """Spatial-softmax keypoints per camera; keypoint 0 is trained onto the named object."""
    film_text: bool = False
    """FiLM the conv features by the instruction (RT-1 style), so the keypoints find the named object."""
    cameras: list[str] = field(default_factory=lambda: ["observation.images.agentview",
                                                        "observation.images.wrist"])
    """Observation keys of the cameras the policy reads, in token order."""
    state_dim: int = ranged(5, lo=1)
    """Width of observation.state (x, y, z, yaw, finger opening)."""
    command_input: bool = False
    """Also read the commanded pose's lead over the measured one (the command runs ahead while moving)."""
    triangulate_target: bool = False
    """Also read where keypoint 0 of both cameras puts the target, triangulated in metres (two conv cameras)."""
    max_text_tokens: int = ranged(24, lo=1)
    """Word tokens of the conditioning text (longer texts are cut)."""
    goal_pool: int = ranged(16, lo=1)
    """At most this many goal (and phi image) tokens: average pooling over phi's grid."""
    action_dim: int = ranged(5, lo=1)
    """Width of one action (dx, dy, dz, dyaw, grip)."""
    chunk_size: int = ranged(10, lo=1)
    """Actions per flow-matching chunk (k)."""
    grounding_scale: float = positive(0.1)
    """Metres per unit of the grounding head's output (the target's offset from the gripper)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.variant not in VARIANTS:
            raise HwmError(f"vla variant must be one of {VARIANTS}, got {self.variant!r}")
        if self.backbone not in ("tiny", "paligemma"):
            raise HwmError(f"vla backbone must be 'tiny' or 'paligemma', got {self.backbone!r}")
        if self.backbone == "paligemma" and not self.pretrained_path:
            raise HwmError("the paligemma backbone needs pretrained_path (a local PaliGemma folder)")
        if self.image_tokenizer not in IMAGE_TOKENIZERS:
            raise HwmError(f"image_tokenizer must be one of {IMAGE_TOKENIZERS}, got {self.image_tokenizer!r}")
        if self.num_heads % self.num_kv_heads:
            raise HwmError("num_heads must be a multiple of num_kv_heads")
        if self.triangulate_target and (self.image_tokenizer != "conv" or len(self.cameras) != 2):
            raise HwmError("triangulate_target needs image_tokenizer='conv' and two cameras")

    @property
    def state_input_dim(self) -> int:
        """Width of the state vector the understanding expert reads (q, the command's lead, the triangulated
        target)."""
        from hwm.models.vla.geometry_vla import FEATURES

        return self.state_dim + (4 if self.command_input else 0) + (FEATURES if self.triangulate_target else 0)

    @property
    def uses_goal(self) -> bool:
        return self.variant == "hwm"

    @property
    def trains_on_segments(self) -> bool:
        """The guided variants learn one subtask at a time; the unguided one whole episodes."""
        return self.variant != "unguided"


@dataclass
class VlaTrainingConfig(Checked):
    """The schedule, the losses and how training samples its data."""

    steps: int = ranged(6000, lo=1)
    """Optimizer steps."""
    batch_size: int = ranged(64, lo=1)
    """Samples per step."""
    lr: float = positive(1e-3)
    """Peak learning rate (AdamW, linear warm-up, cosine decay)."""
    warmup_steps: int = ranged(200, lo=0)
    """Steps of linear warm-up."""
    weight_decay: float = ranged(0.01, lo=0)
    """AdamW weight decay."""
    ema_decay: float = fraction(0.999, hi_open=True)
    """Decay of the weights' moving average; the saved policy holds the average."""
    completion_weight: float = ranged(0.5, lo=0)
    """Weight of the completion head's BCE next to the flow loss."""
    grounding_weight: float = ranged(1.0, lo=0)
    """Weight of the grounding losses (target offset from [CLS], keypoint 0 heatmaps); needs logic.target_position."""
    shift_pixels: int | list[int] = field(default=4, metadata=bounds(lo=0))
    """Random-shift augmentation in pixels: one value for every camera, or one per camera in `cameras` order."""
    color_jitter: float = fraction(0.15)
    """Brightness / contrast / saturation factors drawn in [1 - j, 1 + j]."""
    balance_primitives: bool = True
    """Sample each primitive type with mass ~ sqrt(its frames), so rare primitives are seen more."""
    primitive_weights: dict[str, float] | None = None
    """Extra sampling mass per primitive type, e.g. {"close-drawer drawer_1": 1.5}."""
    max_segment_frames: int | None = ranged(150, lo=1)
    """Never sample subtask segments longer than this (an expert flailing in a jammed state); None keeps all."""
    skip_injected: bool = False
    """Never sample frames where the expert acts out a deliberate mistake (logic.injected); its correction is kept."""
    correction_weight: float = positive(1.0)
    """Sampling factor of the first correction_frames frames after such a mistake."""
    correction_frames: int = ranged(20, lo=0)
    """How many frames after a deliberate mistake count as its correction."""
    lead_in_frames: int = ranged(0, lo=0)
    """Also start each segment from up to this many of the previous subtask's retreat frames (where the runtime
    hands over)."""
    init_from: str | list[dict[str, Any]] | None = None
    """Warm start: copy every tensor whose name and shape match from this policy folder ("A+B": B over A), or from
    a list of sources [{"path": folder, "only": [tensor-name prefixes]}, ...] (later ones override earlier ones;
    without "only" every tensor)."""
    seed: int = seed_field(0)
    """Seed of the sampler, the noise and the initialisation."""

    def __post_init__(self) -> None:
        super().__post_init__()  # types, finite numbers, the ranges declared above
        if self.primitive_weights and any(not w > 0 for w in self.primitive_weights.values()):
            raise HwmError(f"primitive_weights must be positive, got {self.primitive_weights}")

    def camera_shifts(self, cameras: list[str]) -> list[int]:
        """The random-shift range in pixels of each camera, in ``cameras`` order."""
        if not isinstance(self.shift_pixels, list):
            return [self.shift_pixels] * len(cameras)
        if len(self.shift_pixels) != len(cameras):
            raise HwmError(f"shift_pixels has {len(self.shift_pixels)} values for {len(cameras)} cameras {cameras}")
        return list(self.shift_pixels)


@dataclass
class VlaInferenceConfig(Checked):
    """How a trained policy acts; changing these needs no retraining (``--set`` at evaluation)."""

    n_action_steps: int = ranged(5, lo=1)
    """Actions executed from each sampled chunk before sampling the next."""
    num_denoise_steps: int = ranged(10, lo=1)
    """Euler steps that integrate the flow from noise to a chunk."""
    compile: bool = False
    """``torch.compile`` the prefix, Euler-step and completion-head passes (needs a C++ compiler; the first chunk
    of each process compiles them, seconds): about 1.5x faster on a CPU, the same actions up to the last bits."""


@dataclass
class VlaDerived:
    """What training computed from its inputs, saved with the checkpoint (not options)."""

    vocab: list[str] = field(default_factory=list)
    """The word-level vocabulary of the conditioning texts."""
    camera_geometry: dict | None = None
    """Pinhole model of each camera (triangulate_target), read from the simulator's scene."""
    goal_dim: int = 0
    """Width of one phi token of the frozen encoder (0 without one)."""
    goal_tokens: int = 0
    """phi tokens per image (0 without an encoder)."""
    encoder_path: str | None = None
    """The frozen encoder the policy was trained with (its fingerprint is in the weights' metadata)."""


def check_fits(cfg: VlaConfig, inference: VlaInferenceConfig) -> None:
    if inference.n_action_steps > cfg.chunk_size:
        raise HwmError(f"n_action_steps must be in [1, chunk_size={cfg.chunk_size}], got {inference.n_action_steps}")


_MICRO = dict(num_layers=2, num_heads=2, num_kv_heads=2, head_dim=16, width_understanding=32, width_goal=32,
              width_action=32, mlp_understanding=64, mlp_goal=64, mlp_action=64, image_size=32,
              conv_channels=[8, 16, 16], image_grid=2, keypoints=4, chunk_size=4, max_text_tokens=12, goal_pool=4,
              film_text=True)
# The paper (pi0.5 recipe): PaliGemma-initialised understanding expert (Gemma 2B: 18 layers, 8 heads, 1 KV head,
# head_dim 256, width 2048), Gemma-300M-sized goal and action experts (width 1024), 224 px phi tokens, chunk 10
# (openpi pi05_libero), lr 5e-5, 60k steps.
_PAPER = dict(backbone="paligemma", pretrained_path="/path/to/paligemma-3b-pt-224", num_layers=18, num_heads=8,
              num_kv_heads=1, head_dim=256, width_understanding=2048, width_goal=1024, width_action=1024,
              mlp_understanding=16384, mlp_goal=4096, mlp_action=4096, image_tokenizer="phi", image_size=224,
              max_text_tokens=48, goal_pool=256)
PRESETS: dict[str, VlaConfig] = {"micro": VlaConfig(**_MICRO), "tiny": VlaConfig(film_text=True),
                                 "paper": VlaConfig(**_PAPER)}
TRAINING_PRESETS: dict[str, VlaTrainingConfig] = {
    "micro": VlaTrainingConfig(steps=20, batch_size=8, warmup_steps=2),
    "tiny": VlaTrainingConfig(),
    "paper": VlaTrainingConfig(steps=60_000, batch_size=32, lr=5e-5, warmup_steps=1000),
}
INFERENCE_PRESETS: dict[str, VlaInferenceConfig] = {
    "micro": VlaInferenceConfig(n_action_steps=2, num_denoise_steps=3),
    "tiny": VlaInferenceConfig(),
    "paper": VlaInferenceConfig(),
}
PART_CLASSES = {"model": VlaConfig, "training": VlaTrainingConfig, "inference": VlaInferenceConfig}
check_unique_fields(PART_CLASSES)
PART_PRESETS = {name: {"model": PRESETS[name], "training": TRAINING_PRESETS[name],
                       "inference": INFERENCE_PRESETS[name]} for name in PRESETS}


def preset(name: str, **overrides: Any) -> VlaConfig:
    """The network config of a preset, with model-field overrides."""
    return pick_preset(PRESETS, name, overrides, "vla")


def config_parts(name: str = "tiny", **overrides: Any) -> dict[str, Any]:
    """{"model", "training", "inference"} of a preset; each override goes to the part that has the field."""
    parts = pick_parts(PART_PRESETS, name, overrides, "vla")
    check_fits(parts["model"], parts["inference"])
    return parts
