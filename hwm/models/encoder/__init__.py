"""Frozen vision encoder φ: patch feature tokens and a pooled vector per image (docs/architecture.md)."""

from hwm.models.encoder.configuration_encoder import EncoderConfig, preset
from hwm.models.encoder.modeling_encoder import EncoderOutput, VisionEncoder, load_frozen_encoder

__all__ = ["EncoderConfig", "EncoderOutput", "VisionEncoder", "load_frozen_encoder", "preset"]
