"""Configuration of the frozen vision encoder φ (a SigLIP vision tower at every scale).

``EncoderConfig`` is what rebuilding the network needs; ``EncoderTrainingConfig`` is the masked-patch
pretraining of the tiny encoder (a pretrained SigLIP is used as is). The encoder has no run-time options.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from hwm.configs import Checked, fraction, positive, ranged, seed_field
from hwm.errors import HwmError
from hwm.models.common.presets import check_unique_fields, pick_parts, pick_preset


@dataclass
class EncoderConfig(Checked):
    type: ClassVar[str] = "encoder"

    backbone: str = "tiny"
    """"tiny": a random-init SiglipVisionModel pretrained here on simulator frames; "pretrained": a local SigLIP."""
    pretrained_path: str | None = None
    """Local SigLIP folder of the pretrained backbone (nothing is downloaded)."""
    image_size: int = ranged(128, lo=1)
    """Input pixels per side; objects are ~8-12 px across at 128 px, so frames are not downsampled further."""
    patch_size: int = ranged(16, lo=1)
    """Pixels per patch side: 128 / 16 = 8 x 8 = 64 tokens (the token count, not the pixels, sets the cost)."""
    hidden_size: int = ranged(128, lo=1)
    """Width of the transformer and of every output token (the feature dimension D)."""
    num_layers: int = ranged(4, lo=1)
    """Transformer layers."""
    num_heads: int = ranged(4, lo=1)
    """Attention heads per layer."""
    intermediate_size: int = ranged(256, lo=1)
    """Hidden width of each layer's MLP."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.backbone not in ("tiny", "pretrained"):
            raise HwmError(f"encoder backbone must be 'tiny' or 'pretrained', got {self.backbone!r}")
        if self.backbone == "pretrained" and not self.pretrained_path:
            raise HwmError("the pretrained encoder needs pretrained_path (a local SigLIP folder)")
        if self.image_size % self.patch_size:
            raise HwmError(f"image_size {self.image_size} is not a multiple of patch_size {self.patch_size}")

    @property
    def num_tokens(self) -> int:
        return (self.image_size // self.patch_size) ** 2


@dataclass
class EncoderTrainingConfig(Checked):
    mask_ratio: float = fraction(0.3, hi_open=True)
    """Fraction of patches hidden (set to grey) in the masked-patch pretraining (MaskedPatchAutoencoder)."""
    steps: int = ranged(3000, lo=0)
    """Optimizer steps (0: only write the config, as for a pretrained SigLIP)."""
    batch_size: int = ranged(48, lo=1)
    """Frames per step."""
    lr: float = positive(1e-3)
    """Peak learning rate (AdamW, cosine decay)."""
    warmup_steps: int = ranged(100, lo=0)
    """Linear warm-up steps of the learning rate."""
    seed: int = seed_field(0)
    """Seed of the batch order and the masks."""


CLASSES: dict[str, type] = {"model": EncoderConfig, "training": EncoderTrainingConfig}
check_unique_fields(CLASSES)
DERIVED = ("num_tokens", "dim")  # the token grid and width of the features, from the backbone itself
REMOVED: dict[str, Any] = {}

PRESETS: dict[str, dict[str, Any]] = {
    # For tests: a few steps in seconds on 32 px images.
    "micro": {"model": EncoderConfig(image_size=32, patch_size=8, hidden_size=32, num_layers=2, num_heads=2,
                                     intermediate_size=64),
              "training": EncoderTrainingConfig(steps=4, batch_size=4, warmup_steps=1)},
    # CPU default: ~0.6M parameters, 64 tokens x 128 dims per image.
    "tiny": {"model": EncoderConfig(), "training": EncoderTrainingConfig()},
    # The paper: SigLIP (e.g. google/siglip-so400m-patch14-224) from a local folder; 256 tokens x 1152.
    "paper": {"model": EncoderConfig(backbone="pretrained", pretrained_path="/path/to/siglip-so400m-patch14-224",
                                     image_size=224, patch_size=14, hidden_size=1152, num_layers=27, num_heads=16,
                                     intermediate_size=4304),
              "training": EncoderTrainingConfig(steps=0)},
}
PRESET_NAMES = tuple(PRESETS)


def config_parts(preset: str = "tiny", **overrides: Any) -> dict[str, Any]:
    """The config parts of a preset, each override routed to the part that has the field."""
    return pick_parts(PRESETS, preset, overrides, "encoder")


def preset(name: str, **overrides: Any) -> EncoderConfig:
    """The model config of a preset (overrides: model fields only)."""
    return pick_preset({k: v["model"] for k, v in PRESETS.items()}, name, overrides, "encoder")
