"""Configuration of the frozen vision encoder φ (a SigLIP vision tower at every scale)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from hwm.errors import HwmError
from hwm.models.common.presets import pick_preset


@dataclass
class EncoderConfig:
    type: ClassVar[str] = "encoder"
    format_version: ClassVar[int] = 1

    # "tiny": a random-init transformers SiglipVisionModel that our code pretrains on simulator frames;
    # "pretrained": SigLIP weights from a local folder (the paper), used as is.
    backbone: str = "tiny"
    pretrained_path: str | None = None
    # 128 px frames with 16 px patches: 8 x 8 = 64 tokens. Objects are ~8-12 px across at 128 px, so we
    # do not downsample (at 64 px they shrink to a few pixels); the token count, not the pixels, sets the cost.
    image_size: int = 128
    patch_size: int = 16
    hidden_size: int = 128
    num_layers: int = 4
    num_heads: int = 4
    intermediate_size: int = 256
    # Pretraining (tiny only): masked-patch reconstruction, see modeling_encoder.MaskedPatchAutoencoder.
    mask_ratio: float = 0.3
    steps: int = 3000
    batch_size: int = 48
    lr: float = 1e-3
    warmup_steps: int = 100
    seed: int = 0

    def __post_init__(self) -> None:
        if self.backbone not in ("tiny", "pretrained"):
            raise HwmError(f"encoder backbone must be 'tiny' or 'pretrained', got {self.backbone!r}")
        if self.backbone == "pretrained" and not self.pretrained_path:
            raise HwmError("the pretrained encoder needs pretrained_path (a local SigLIP folder)")
        if self.image_size % self.patch_size:
            raise HwmError(f"image_size {self.image_size} is not a multiple of patch_size {self.patch_size}")
        if not 0.0 <= self.mask_ratio < 1.0:
            raise HwmError(f"mask_ratio must be in [0, 1), got {self.mask_ratio}")

    @property
    def num_tokens(self) -> int:
        return (self.image_size // self.patch_size) ** 2


PRESETS: dict[str, EncoderConfig] = {
    # For tests: a few steps in seconds on 32 px images.
    "micro": EncoderConfig(image_size=32, patch_size=8, hidden_size=32, num_layers=2, num_heads=2,
                           intermediate_size=64, steps=4, batch_size=4, warmup_steps=1),
    # CPU default: ~0.6M parameters, 64 tokens x 128 dims per image.
    "tiny": EncoderConfig(),
    # The paper: SigLIP (e.g. google/siglip-so400m-patch14-224) from a local folder; 256 tokens x 1152.
    "paper": EncoderConfig(backbone="pretrained", pretrained_path="/path/to/siglip-so400m-patch14-224",
                           image_size=224, patch_size=14, hidden_size=1152, num_layers=27, num_heads=16,
                           intermediate_size=4304, steps=0),
}


def preset(name: str, **overrides) -> EncoderConfig:
    return pick_preset(PRESETS, name, overrides, "encoder")
