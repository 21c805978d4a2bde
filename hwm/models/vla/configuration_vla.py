"""Configuration of the guided VLA policy (DESIGN §1.5-1.6, §2).

One class serves the four variants of the paper's comparison (Table 1):

- ``unguided``: the full task instruction, no goal expert, trained on whole episodes (the pi0.5 row);
- ``language``: the current subtask as an instruction sentence, no goal expert (LLM-guided);
- ``logic``: the canonical logical action a_{m+1}, no goal expert (logic-guided);
- ``hwm``: a_{m+1} plus the goal expert over the latent subgoal f^{m+1} (H-WM).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from hwm.errors import HwmError
from hwm.models.common.presets import pick_preset

VARIANTS = ("unguided", "language", "logic", "hwm")
IMAGE_TOKENIZERS = ("conv", "phi")
PLACE_TARGETS = ("object", "destination")


# VlaConfig fields that only change how a trained policy acts (``hwm eval vla --set``, ``hwm eval --set``),
# not its weights.
INFERENCE_FIELDS = ("n_action_steps", "num_denoise_steps", "temporal_ensemble", "action_samples", "noise_scale",
                    "fixed_noise")


@dataclass
class VlaConfig:
    type: ClassVar[str] = "vla"
    format_version: ClassVar[int] = 1

    variant: str = "hwm"
    # Backbones: "tiny" = random-init transformers GemmaConfig experts; "paligemma" = the
    # understanding expert initialised from a local PaliGemma checkpoint (pretrained_path).
    backbone: str = "tiny"
    pretrained_path: str | None = None
    # Experts share one attention per layer: depth, heads and head_dim must match; widths may differ.
    num_layers: int = 4
    num_heads: int = 4
    num_kv_heads: int = 4
    head_dim: int = 32
    width_understanding: int = 128
    width_goal: int = 128
    width_action: int = 128
    mlp_understanding: int = 256
    mlp_goal: int = 256
    mlp_action: int = 256
    # Understanding inputs. "conv": a small trainable CNN tokenizer on raw pixels (default, see the
    # README for the measurement); "phi": the frozen vision encoder's patch tokens, projected.
    image_tokenizer: str = "conv"
    image_size: int = 64  # pixels the conv tokenizer sees (frames are resized to this)
    conv_channels: list[int] = field(default_factory=lambda: [32, 64, 96])
    image_grid: int = 4  # conv tokens per camera = grid x grid (plus one spatial-softmax keypoint token)
    keypoints: int = 16
    # FiLM the conv features by the instruction (RT-1 style), so the keypoints find the named object.
    # False for policies saved before it existed.
    film_text: bool = False
    cameras: list[str] = field(default_factory=lambda: ["observation.images.agentview",
                                                        "observation.images.wrist"])
    state_dim: int = 5
    # Also feed the commanded pose's lead over the measured one, (command - q)[:4] / WINDUP: the actions move
    # the *command*, which runs up to 5 cm ahead of the gripper while it moves, so the same observed pose
    # needs different actions (session 12: demonstrations stop commanding 1-2 cm short of the object because
    # the lag closes the rest; a policy that arrives slowly stops there too and grasps beside it). Replayed
    # from the recorded actions in training, tracked by the policy from its own actions at run time.
    command_input: bool = False
    # Also feed where keypoint 0 of the two cameras puts the target in metres: their rays through the
    # cameras' pinhole models (camera_geometry, set from the simulator at training time), closest point
    # minus the TCP, and the gap between the rays (models/vla/geometry_vla.py; session 16). Needs the conv
    # tokenizer and the grounding loss (which trains keypoint 0 onto the named object).
    triangulate_target: bool = False
    camera_geometry: dict | None = None
    max_text_tokens: int = 24
    vocab: list[str] = field(default_factory=list)  # word-level vocabulary, set from the data
    # Goal expert input: phi tokens of the subgoal image (hwm variant only); set from the encoder.
    encoder_path: str | None = None
    goal_dim: int = 0
    goal_tokens: int = 0
    goal_pool: int = 16  # at most this many goal tokens (adaptive average pooling over phi's grid)
    # Session 25: the goal expert also reads the change f_goal - phi(the subtask's first agent-view frame) at
    # phi's full grid (each pooled token gets its cell's unpooled differences, space-to-depth) through a
    # zero-initialised projection, so a warm start acts as before. The change is where the subgoal differs from
    # the scene (e.g. the free spot the object goes to), which pooled f_goal alone blurs away.
    goal_delta: bool = False
    # Session 27: a destination head reads phi's full grid of f_goal and of the subtask's first agent-view frame
    # (a per-cell MLP: a softmax over cells, each with its own position estimate) and says where a place / put-in
    # leaves its object (trained on the segment's last frame of logic.target_position; other primitives give no
    # loss); that point and its offset from the gripper enter the goal tokens of places / put-ins (only: elsewhere
    # the untrained head's answer shifts between f_goal and f_pred) through a zero-initialised projection (a warm
    # start acts as before). Where the views alone leave the spot open (the second object on a tray whose first
    # spot is taken) the subgoal then names it as a point to move to, not only as image features.
    goal_destination: bool = False
    destination_lr_scale: float = 10.0  # the head's learning rate over the policy's (it starts from scratch)
    # Session 28: what point the policy reads in training (the run time always reads the head's): "head" (its
    # detached answer, session 27) or "demo" (where the demonstration leaves the object, plus Gaussian noise of
    # destination_noise metres per axis, about the head's error on f_pred): a teacher, so that the point is worth
    # following even where the goal tokens are sharp. With destination_action the point (offset from the gripper)
    # also enters every action token through a zero-initialised projection: one hop nearer the motion than the goal
    # tokens, where session 27's policies moved with the point but not onto it.
    destination_input: str = "head"
    destination_noise: float = 0.015
    destination_action: bool = False
    # Action expert
    action_dim: int = 5
    chunk_size: int = 10  # k
    n_action_steps: int = 5  # execute the first n of k, then re-plan
    # Temporal ensembling at inference (ACT, Zhao et al. 2023): the action executed at step t is the
    # weighted mean of what every chunk sampled so far (in this subtask) planned for t, weights
    # exp(-m * i) with i = 0 for the oldest such chunk; None executes the newest chunk's actions as they
    # are. m > 0 trusts older plans more, m < 0 newer ones. A chunk is still sampled every n_action_steps
    # steps, so the cost does not change. Off by default: session 16 measured no clear gain (docs/vla.md).
    temporal_ensemble: float | None = None
    num_denoise_steps: int = 10
    # Action chunks drawn per replan (one batch through the action expert, the prefix cached once); the
    # executed chunk is their mean, an estimate of the conditional mean action in place of one draw.
    action_samples: int = 1
    # The flow's starting noise at inference: its scale (a temperature; 0 integrates from the mean, a
    # deterministic policy) and whether one draw is kept for the whole subtask (``fixed_noise``) instead of a
    # fresh draw per chunk. A fresh draw every chunk can switch between modes of the action distribution every
    # n_action_steps steps, which shows as hovering above an object; one draw per subtask keeps the mode.
    noise_scale: float = 1.0
    fixed_noise: bool = False
    # Time conditioning of the action expert: "concat" = pi0-style MLP over [action emb, sincos(t)]
    # per action token (the only mode implemented; adaRMSNorm would need a patched Gemma norm).
    time_conditioning: str = "concat"
    completion_weight: float = 0.5  # weight of the completion-head BCE next to the flow loss
    # Grounding head: an MLP on [CLS] regresses where a_{m+1}'s first argument is, relative to the
    # gripper (dataset column logic.target_position, in units of grounding_scale metres). Without it
    # the tiny policy never binds an object's name to its appearance and grasps the wrong object.
    # 0 disables the head (policies saved before it existed load with 0).
    grounding_weight: float = 0.0
    grounding_scale: float = 0.1
    # What the grounding head (and keypoint 0, whose triangulation feeds the policy) locates during a place or
    # put-in: "object" (the held object, which is where the gripper already is) or "destination" (where the
    # demonstration leaves that object: its position at the segment's last frame). In the sessions 22-23 EVAL LoHo
    # episodes 16 of 107 H-WM tray places after a successful pick put the object down on one placed before it:
    # "destination" asks the policy to find the free spot (round 23, a short fine-tune with it: worse, not shipped).
    place_target: str = "object"
    # Training
    steps: int = 6000
    batch_size: int = 64
    lr: float = 1e-3
    warmup_steps: int = 200
    weight_decay: float = 0.01
    ema_decay: float = 0.999
    # Random-shift crop augmentation (at image_size): one value for every camera, or one per camera in
    # `cameras` order. A shift moves the content of a gripper-mounted camera relative to the gripper, which
    # is the very offset a grasp must get right: at 64 px a 4-pixel wrist shift is 1-3 cm, the size of the
    # miss in failed picks (session 11), so e.g. [4, 0] shifts the agent view only.
    shift_pixels: int | list[int] = 4
    color_jitter: float = 0.15  # brightness/contrast/saturation factors in [1 - j, 1 + j]
    goal_noise: float = 0.0  # std of Gaussian noise on goal tokens in training (mimics f_pred error)
    # Session 27: the fraction of training rows whose goal tokens are the visual world model's f_pred for their
    # segment (its run-time query from the segment's first frame, computed once when training starts) instead of the
    # true f_goal, so the goal expert (and the destination head) learn from what they get at run time. Needs vwm_path.
    goal_pred_mix: float = 0.0
    vwm_path: str | None = None
    balance_primitives: bool = True  # sample subtask types ~ count^-1/2 (rare primitives seen more)
    # Extra sampling mass per primitive type (primitive_type names, e.g. {"take-out basket_1": 2.0}), on top
    # of the balancing: the primitives that fail most in `hwm eval vla` can be shown more often.
    primitive_weights: dict[str, float] | None = None
    # Sampling weight of each training dataset (`--data` order; None = 1 each): weight 3 draws a dataset's
    # frames as often as listing it three times would, without loading it three times.
    data_weights: list[float] | None = None
    # Subtask segments longer than this are never sampled: an expert that needs them is flailing in a
    # jammed state (demonstrations take at most ~100 frames; some recovery takeovers from a policy's odd
    # state took thousands). None keeps every segment.
    max_segment_frames: int | None = 150
    # Never sample a frame where the expert acts out a deliberate mistake (column logic.injected: a
    # missed grasp, an off-target descent); its correction afterwards is still learned.
    skip_injected: bool = False
    # The first correction_frames frames after such a mistake (the expert correcting a near miss, the
    # frames where the action depends on a small offset) are drawn correction_weight times as often.
    correction_weight: float = 1.0
    correction_frames: int = 20
    # Lead-in: a subtask segment also starts from up to this many of the previous subtask's last frames
    # after its effect holds (its retreat), conditioned on the new subtask, as extra rows with the
    # recorded actions. The runtime hands over when the completion head fires, partway through that
    # retreat; without this the next policy only ever starts where the expert's retreat ended (a policy
    # left low inside the drawer then slid sideways into the cabinet). 0 = off (saved policies before it).
    lead_in_frames: int = 0
    # Warm start from another trained policy folder: every tensor whose name and shape match is copied
    # (e.g. H-WM from logic-guided: understanding and action experts; the goal expert starts fresh).
    # "A+B" copies from A, then from B over it: "runs/vla/hwm/model+runs/vla/logic_new/model" keeps the
    # H-WM policy's goal expert and takes every other tensor from the newer logic-guided policy.
    init_from: str | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise HwmError(f"vla variant must be one of {VARIANTS}, got {self.variant!r}")
        if self.backbone not in ("tiny", "paligemma"):
            raise HwmError(f"vla backbone must be 'tiny' or 'paligemma', got {self.backbone!r}")
        if self.backbone == "paligemma" and not self.pretrained_path:
            raise HwmError("the paligemma backbone needs pretrained_path (a local PaliGemma folder)")
        if self.image_tokenizer not in IMAGE_TOKENIZERS:
            raise HwmError(f"image_tokenizer must be one of {IMAGE_TOKENIZERS}, got {self.image_tokenizer!r}")
        if self.time_conditioning != "concat":
            raise HwmError(f"time_conditioning {self.time_conditioning!r} is not implemented (use 'concat')")
        if self.num_heads % self.num_kv_heads:
            raise HwmError("num_heads must be a multiple of num_kv_heads")
        if self.grounding_weight < 0 or self.grounding_scale <= 0:
            raise HwmError("grounding_weight must be >= 0 and grounding_scale > 0")
        if self.place_target not in PLACE_TARGETS:
            raise HwmError(f"place_target must be one of {PLACE_TARGETS}, got {self.place_target!r}")
        if self.max_segment_frames is not None and self.max_segment_frames < 1:
            raise HwmError(f"max_segment_frames must be >= 1 or None, got {self.max_segment_frames}")
        if self.correction_weight <= 0 or self.correction_frames < 0:
            raise HwmError(f"correction_weight must be > 0 and correction_frames >= 0, got {self.correction_weight}, "
                           f"{self.correction_frames}")
        if self.data_weights is not None and (not self.data_weights or any(not w > 0 for w in self.data_weights)):
            raise HwmError(f"data_weights must be positive numbers, one per dataset, got {self.data_weights}")
        if self.primitive_weights and any(not w > 0 for w in self.primitive_weights.values()):
            raise HwmError(f"primitive_weights must be positive, got {self.primitive_weights}")
        if isinstance(self.shift_pixels, list) and len(self.shift_pixels) != len(self.cameras):
            raise HwmError(f"shift_pixels has {len(self.shift_pixels)} values for {len(self.cameras)} cameras "
                           f"{self.cameras}")
        if any(not isinstance(v, int) or v < 0 for v in self.camera_shifts):
            raise HwmError(f"shift_pixels must be non-negative integers, got {self.shift_pixels}")
        if self.triangulate_target and (self.image_tokenizer != "conv" or len(self.cameras) != 2
                                        or self.grounding_weight <= 0):
            raise HwmError("triangulate_target needs image_tokenizer='conv', two cameras and grounding_weight > 0 "
                           "(the grounding loss puts keypoint 0 on the target)")
        if not isinstance(self.action_samples, int) or self.action_samples < 1:
            raise HwmError(f"action_samples must be a positive integer, got {self.action_samples!r}")
        if isinstance(self.noise_scale, bool) or not isinstance(self.noise_scale, (int, float)) \
                or not self.noise_scale >= 0:
            raise HwmError(f"noise_scale must be a number >= 0, got {self.noise_scale!r}")
        if not isinstance(self.fixed_noise, bool):
            raise HwmError(f"fixed_noise must be true or false, got {self.fixed_noise!r}")
        if not 0.0 <= self.goal_pred_mix <= 1.0:
            raise HwmError(f"goal_pred_mix must be in [0, 1], got {self.goal_pred_mix}")
        if self.goal_pred_mix > 0 and (not self.uses_goal or not self.vwm_path):
            raise HwmError("goal_pred_mix needs the hwm variant and vwm_path (the visual world model whose f_pred "
                           f"is mixed in), got variant={self.variant!r}, vwm_path={self.vwm_path!r}")
        if self.goal_delta and not self.uses_goal:
            raise HwmError(f"goal_delta needs the hwm variant (the goal expert), not {self.variant!r}")
        if self.goal_destination and (not self.uses_goal or self.grounding_weight <= 0):
            raise HwmError("goal_destination needs the hwm variant (the goal expert) and grounding_weight > 0 (it "
                           f"learns from the target column and shares its weight), got variant={self.variant!r}, "
                           f"grounding_weight={self.grounding_weight}")
        if self.destination_input not in ("head", "demo"):
            raise HwmError(f"destination_input must be 'head' or 'demo', got {self.destination_input!r}")
        if (self.destination_input != "head" or self.destination_action) and not self.goal_destination:
            raise HwmError("destination_input / destination_action need goal_destination (the head whose point the "
                           "policy reads at run time)")
        if not self.destination_noise >= 0:
            raise HwmError(f"destination_noise must be >= 0 metres, got {self.destination_noise}")
        if not 1 <= self.n_action_steps <= self.chunk_size:
            raise HwmError(f"n_action_steps must be in [1, chunk_size={self.chunk_size}], got {self.n_action_steps}")

    @property
    def camera_shifts(self) -> list[int]:
        """The random-shift range in pixels of each camera, in `cameras` order."""
        if isinstance(self.shift_pixels, list):
            return list(self.shift_pixels)
        return [self.shift_pixels] * len(self.cameras)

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
    def uses_goal_start(self) -> bool:
        """Whether the goal expert also reads phi of the subtask's first agent-view frame."""
        return self.goal_delta or self.goal_destination

    @property
    def trains_on_segments(self) -> bool:
        """The guided variants learn one subtask at a time; the unguided one whole episodes."""
        return self.variant != "unguided"


PRESETS: dict[str, VlaConfig] = {
    # For tests: a forward/backward in milliseconds.
    "micro": VlaConfig(num_layers=2, num_heads=2, num_kv_heads=2, head_dim=16, width_understanding=32,
                       width_goal=32, width_action=32, mlp_understanding=64, mlp_goal=64, mlp_action=64,
                       image_size=32, conv_channels=[8, 16, 16], image_grid=2, keypoints=4, chunk_size=4,
                       n_action_steps=2, num_denoise_steps=3, steps=20, batch_size=8, warmup_steps=2,
                       max_text_tokens=12, goal_pool=4, grounding_weight=1.0, film_text=True),
    # CPU default: ~2.5M parameters, 64 px, chunk 10, execute 5.
    "tiny": VlaConfig(grounding_weight=1.0, film_text=True),
    # The paper (pi0.5 recipe): PaliGemma-initialised understanding expert (Gemma 2B: 18 layers, 8 heads,
    # 1 KV head, head_dim 256, width 2048), Gemma-300M-sized goal and action experts (width 1024), 224 px
    # phi tokens, chunk 10 (openpi pi05_libero), lr 5e-5, 60k steps.
    "paper": VlaConfig(backbone="paligemma", pretrained_path="/path/to/paligemma-3b-pt-224", num_layers=18,
                       num_heads=8, num_kv_heads=1, head_dim=256, width_understanding=2048, width_goal=1024,
                       width_action=1024, mlp_understanding=16384, mlp_goal=4096, mlp_action=4096,
                       image_tokenizer="phi", image_size=224, max_text_tokens=48, goal_pool=256,
                       steps=60_000, batch_size=32, lr=5e-5, warmup_steps=1000, ema_decay=0.999,
                       grounding_weight=1.0),
}


def preset(name: str, **overrides) -> VlaConfig:
    return pick_preset(PRESETS, name, overrides, "vla")
