"""Configuration of the logical world model (a causal LM over CoT traces).

``LwmConfig``: what rebuilding the network and its prompts needs; ``LwmTrainingConfig``: the fine-tuning;
``LwmInferenceConfig``: how it decodes. The vocabulary size comes from the tokenizer and is stored under
``derived`` in ``config.json``. The search over its proposals is configured per call
(``hwm.models.lwm.search_lwm.SearchConfig``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

from hwm.configs import Checked, fraction, positive, ranged, seed_field
from hwm.errors import HwmError
from hwm.models.common.presets import check_unique_fields, pick_parts, pick_preset


@dataclass
class LwmConfig(Checked):
    type: ClassVar[str] = "lwm"

    backbone: str = "tiny"
    """"tiny": a random-init Qwen3 with our tokenizer; "pretrained": a local Hugging Face checkpoint (the paper)."""
    pretrained_path: str | None = None
    """Local folder of the pretrained backbone (the paper: Qwen3-4B-Instruct); nothing is downloaded."""
    hidden_size: int = ranged(192, lo=1)
    """Width of the tiny Qwen3."""
    num_layers: int = ranged(4, lo=1)
    """Decoder layers of the tiny Qwen3."""
    num_heads: int = ranged(4, lo=1)
    """Query heads per layer."""
    num_kv_heads: int = ranged(2, lo=1)
    """Key/value heads per layer (grouped-query attention; divides num_heads)."""
    head_dim: int = ranged(48, lo=1)
    """Width of one attention head."""
    intermediate_size: int = ranged(512, lo=1)
    """Hidden width of each layer's MLP."""
    max_length: int = ranged(448, lo=1)
    """Longest prompt + completion in tokens; longer training records are dropped (and counted)."""
    chat_format: bool = False
    """Wrap each prompt in the backbone's chat template (pretrained instruction-tuned backbones)."""
    lora_rank: int = ranged(0, lo=0)
    """LoRA rank of a pretrained backbone (0: full fine-tuning)."""
    lora_alpha: int = ranged(32, lo=1)
    """LoRA scaling numerator (the update is scaled by lora_alpha / lora_rank)."""
    lora_dropout: float = fraction(0.05, hi_open=True)
    """Dropout on the LoRA input."""
    lora_targets: list[str] = field(default_factory=lambda: [
        "q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj"])
    """Modules of the backbone that get LoRA adapters."""
    style: str = "cot"
    """What the model reads and writes: "cot" (search + judge records) or "language" (the baseline's subtask lists)."""
    prompt_missing: bool = True
    """Add a <missing> line (the goal atoms the state lacks) to every prompt, in training and search alike."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.backbone not in ("tiny", "pretrained"):
            raise HwmError(f"lwm backbone must be 'tiny' or 'pretrained', got {self.backbone!r}")
        if self.backbone == "pretrained" and not self.pretrained_path:
            raise HwmError("the pretrained lwm backbone needs pretrained_path (a local folder)")
        if self.style not in ("cot", "language"):
            raise HwmError(f"lwm style must be 'cot' or 'language', got {self.style!r}")
        if self.num_heads % self.num_kv_heads:
            raise HwmError("num_heads must be a multiple of num_kv_heads")


@dataclass
class LwmTrainingConfig(Checked):
    search_repeats: int = ranged(2, lo=1)
    """Copies of each search record: every step has one search and several judge records, so the proposer
    is not starved by the judge's data."""
    steps: int = ranged(2400, lo=1)
    """Optimizer steps."""
    batch_size: int = ranged(32, lo=1)
    """Records per step (batched by similar length)."""
    lr: float = positive(2e-3)
    """Peak learning rate (AdamW, cosine decay)."""
    warmup_steps: int = ranged(100, lo=0)
    """Linear warm-up steps of the learning rate."""
    seed: int = seed_field(0)
    """Seed of the initial weights and of the batch order."""


@dataclass
class LwmInferenceConfig(Checked):
    fast_decode: bool = True
    """Decode the tiny backbone with our KV-cached loop (decode_lwm.py) instead of transformers' generate():
    the same greedy output with several times less Python overhead per token."""


CLASSES: dict[str, type] = {"model": LwmConfig, "training": LwmTrainingConfig, "inference": LwmInferenceConfig}
check_unique_fields(CLASSES)
DERIVED = ("vocab_size",)  # the tokenizer's size
REMOVED: dict[str, Any] = {"skip_dropped_states": False}  # no preset or shipped checkpoint set it
ABSENT = {"prompt_missing": False}  # flat configs from before the <missing> line lack the key

PRESETS: dict[str, dict[str, Any]] = {
    # For tests: trains a few steps in seconds.
    "micro": {"model": LwmConfig(hidden_size=48, num_layers=2, num_heads=2, num_kv_heads=1, head_dim=24,
                                 intermediate_size=96, max_length=384),
              "training": LwmTrainingConfig(steps=20, batch_size=8, warmup_steps=2),
              "inference": LwmInferenceConfig()},
    # CPU default: ~2M parameters, trains within an hour on 2 cores.
    "tiny": {"model": LwmConfig(), "training": LwmTrainingConfig(), "inference": LwmInferenceConfig()},
    # The paper: Qwen3-4B-Instruct + LoRA, lr 1e-5, 10k steps (path supplied by the user).
    "paper": {"model": LwmConfig(backbone="pretrained", pretrained_path="/path/to/Qwen3-4B-Instruct-2507",
                                 chat_format=True, lora_rank=16, max_length=2048, prompt_missing=False),
              "training": LwmTrainingConfig(lr=1e-5, steps=10_000, batch_size=16, warmup_steps=100),
              "inference": LwmInferenceConfig()},
}
PRESET_NAMES = tuple(PRESETS)


def config_parts(preset: str = "tiny", **overrides: Any) -> dict[str, Any]:
    """The config parts of a preset, each override routed to the part that has the field."""
    return pick_parts(PRESETS, preset, overrides, "lwm")


def preset(name: str, **overrides: Any) -> LwmConfig:
    """The model config of a preset (overrides: model fields only)."""
    return pick_preset({k: v["model"] for k, v in PRESETS.items()}, name, overrides, "lwm")
