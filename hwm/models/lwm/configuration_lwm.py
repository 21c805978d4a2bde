"""Configuration of the logical world model (a causal LM over CoT traces)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from hwm.errors import HwmError
from hwm.models.common.presets import pick_preset


@dataclass
class LwmConfig:
    type: ClassVar[str] = "lwm"
    format_version: ClassVar[int] = 1

    # Backbone: "tiny" = a random-init Qwen3 architecture with our tokenizer; "pretrained" = a
    # Hugging Face checkpoint from a local path (the paper: Qwen3-4B-Instruct) with LoRA.
    backbone: str = "tiny"
    pretrained_path: str | None = None
    hidden_size: int = 192
    num_layers: int = 4
    num_heads: int = 4
    num_kv_heads: int = 2
    head_dim: int = 48
    intermediate_size: int = 512
    max_length: int = 448  # records longer than this are dropped from training (and counted)
    vocab_size: int = 0  # set from the tokenizer
    chat_format: bool = False  # wrap prompt/completion in the backbone's chat template
    # Decode the tiny backbone with our KV-cached loop (hwm/models/lwm/decode_lwm.py) instead of
    # transformers' generate(): same greedy output, several times less Python overhead per token.
    fast_decode: bool = True
    # LoRA (pretrained backbones only; rank 0 = full fine-tuning)
    lora_rank: int = 0
    lora_alpha: int = 32
    lora_dropout: float = 0.05
    lora_targets: list[str] = field(default_factory=lambda: [
        "q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj"])
    # What the model is trained on: "cot" (search + judge records) or "language" (the baseline:
    # natural-language subtask lists, no states).
    style: str = "cot"
    # Leave out search records whose prompt state had atoms removed (trace --state-dropout): paired with
    # the true step, they teach the model to ignore preconditions (measured: docs/lwm.md).
    skip_dropped_states: bool = False
    # Each step has one search record and several judge records (ok + negatives); repeating the search
    # records keeps the proposer from being starved by the judge's data.
    search_repeats: int = 2
    # Give every prompt a ``<missing>`` line, the goal atoms its state lacks (hwm.data.traces.with_missing),
    # added in ``prompt_ids`` so that training and search read the same text. Off for checkpoints saved
    # before session 14 (their config lacks the key); the tiny preset turns it on.
    prompt_missing: bool = False
    # Training
    steps: int = 2400
    batch_size: int = 32
    lr: float = 2e-3
    warmup_steps: int = 100
    seed: int = 0

    def __post_init__(self) -> None:
        if self.backbone not in ("tiny", "pretrained"):
            raise HwmError(f"lwm backbone must be 'tiny' or 'pretrained', got {self.backbone!r}")
        if self.backbone == "pretrained" and not self.pretrained_path:
            raise HwmError("the pretrained lwm backbone needs pretrained_path (a local folder)")
        if self.style not in ("cot", "language"):
            raise HwmError(f"lwm style must be 'cot' or 'language', got {self.style!r}")
        if self.num_heads % self.num_kv_heads:
            raise HwmError("num_heads must be a multiple of num_kv_heads")


PRESETS: dict[str, LwmConfig] = {
    # For tests: trains a few steps in seconds.
    "micro": LwmConfig(hidden_size=48, num_layers=2, num_heads=2, num_kv_heads=1, head_dim=24,
                       intermediate_size=96, max_length=384, steps=20, batch_size=8, warmup_steps=2,
                       prompt_missing=True),
    # CPU default: ~2M parameters, trains within an hour on 2 cores.
    "tiny": LwmConfig(prompt_missing=True),
    # The paper: Qwen3-4B-Instruct + LoRA, lr 1e-5, 10k steps (path supplied by the user).
    "paper": LwmConfig(backbone="pretrained", pretrained_path="/path/to/Qwen3-4B-Instruct-2507",
                       chat_format=True, lora_rank=16, lr=1e-5, steps=10_000, batch_size=16,
                       warmup_steps=100, max_length=2048),
}


def preset(name: str, **overrides) -> LwmConfig:
    return pick_preset(PRESETS, name, overrides, "lwm")
