"""The frozen vision encoder φ and its self-supervised pretraining objective.

φ maps an image to a set of patch feature tokens (B, N, D) and a pooled vector (B, D). Both scales use
the same class, a ``transformers`` ``SiglipVisionModel``: random-init at ``tiny`` scale (pretrained by
:class:`MaskedPatchAutoencoder`, then frozen), loaded from a local SigLIP folder at ``paper`` scale.

A saved encoder is a model folder (``config.json`` + ``model.safetensors``, see :mod:`hwm.models.io`);
:func:`load_frozen_encoder` returns it in eval mode with gradients off.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from hwm.models.common.legacy import legacy_converter
from hwm.models.encoder.configuration_encoder import CLASSES, DERIVED, REMOVED, EncoderConfig, EncoderTrainingConfig
from hwm.models.io import CONFIG_FILE, WEIGHTS_FILE, CheckpointError, load_parts, load_weights, save_parts, save_weights

_LEGACY = legacy_converter(CLASSES, DERIVED, REMOVED)


@dataclass
class EncoderOutput:
    tokens: torch.Tensor  # (B, N, D) patch features, row-major over the patch grid
    pooled: torch.Tensor  # (B, D)


class VisionEncoder(nn.Module):
    """φ. ``training``: how it was pretrained, kept so that a saved encoder records it."""

    def __init__(self, cfg: EncoderConfig, training: EncoderTrainingConfig | None = None):
        super().__init__()
        from transformers import SiglipVisionConfig, SiglipVisionModel

        self.cfg = cfg
        self.training_cfg = training or EncoderTrainingConfig()
        if cfg.backbone == "pretrained":
            path = Path(cfg.pretrained_path or "")
            if not (path / "config.json").is_file():
                raise CheckpointError(f"no SigLIP checkpoint at {path} (config.json missing); "
                                      "set pretrained_path to a local folder, nothing is downloaded")
            self.backbone = SiglipVisionModel.from_pretrained(str(path), local_files_only=True)
            vc = self.backbone.config  # the checkpoint, not the preset, decides the geometry
        else:
            vc = SiglipVisionConfig(
                hidden_size=cfg.hidden_size, intermediate_size=cfg.intermediate_size,
                num_hidden_layers=cfg.num_layers, num_attention_heads=cfg.num_heads,
                image_size=cfg.image_size, patch_size=cfg.patch_size, num_channels=3,
                vision_use_head=False,  # the pooled vector is the token mean (no untrained MAP head)
            )
            self.backbone = SiglipVisionModel(vc)
        self.image_size, self.patch_size, self.dim = int(vc.image_size), int(vc.patch_size), int(vc.hidden_size)

    @property
    def num_tokens(self) -> int:
        return (self.image_size // self.patch_size) ** 2

    def preprocess(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) uint8 or float in [0, 1] (or (B, H, W, 3) uint8) -> SigLIP input in [-1, 1]."""
        if images.dim() != 4:
            raise ValueError(f"expected a batch of images (B, 3, H, W), got shape {tuple(images.shape)}")
        if images.shape[1] != 3 and images.shape[-1] == 3:
            images = images.permute(0, 3, 1, 2)
        if images.shape[1] != 3:
            raise ValueError(f"expected 3 colour channels, got shape {tuple(images.shape)}")
        x = images.float().div(255.0) if images.dtype == torch.uint8 else images.float()
        if x.shape[-1] != self.image_size or x.shape[-2] != self.image_size:
            x = F.interpolate(x, size=(self.image_size, self.image_size), mode="bilinear",
                              antialias=True, align_corners=False)
        dev = next(self.parameters()).device
        return (x * 2.0 - 1.0).to(dev)  # SigLIP's mean 0.5 / std 0.5

    def forward_pixels(self, pixels: torch.Tensor) -> EncoderOutput:
        out = self.backbone(pixel_values=pixels)
        tokens = out.last_hidden_state
        # SigLIP's attention-pooling head when the checkpoint has one, else the token mean.
        pooled = out.pooler_output if getattr(out, "pooler_output", None) is not None else tokens.mean(dim=1)
        return EncoderOutput(tokens=tokens, pooled=pooled)

    def encode(self, images: torch.Tensor) -> EncoderOutput:
        return self.forward_pixels(self.preprocess(images))

    forward = encode

    def save(self, folder: str | Path) -> Path:
        folder = Path(folder)
        save_parts(folder, self.cfg.type, {"model": self.cfg, "training": self.training_cfg},
                   {"num_tokens": self.num_tokens, "dim": self.dim})
        if self.cfg.backbone == "tiny":  # a pretrained backbone is read from pretrained_path again
            save_weights(folder, self)
        return folder


def _model_folder(path: str | Path) -> Path:
    """Accept the model folder itself or a training run folder holding ``model/``."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"no encoder at {path}: the folder does not exist (train one with "
                              "`hwm train encoder`)")
    if not (path / CONFIG_FILE).is_file() and (path / "model" / CONFIG_FILE).is_file():
        return path / "model"
    return path


def load_frozen_encoder(path: str | Path, device: str | torch.device = "cpu") -> VisionEncoder:
    """The saved encoder, in eval mode, with no gradients; CheckpointError names what is wrong."""
    folder = _model_folder(path)
    parts, derived = load_parts(folder, EncoderConfig.type, CLASSES, legacy=_LEGACY)
    cfg = parts["model"]
    if cfg.backbone == "tiny" and not (folder / WEIGHTS_FILE).is_file():
        raise CheckpointError(f"{folder}: {WEIGHTS_FILE} is missing")
    enc = VisionEncoder(cfg, parts["training"])
    if derived and (derived.get("num_tokens"), derived.get("dim")) != (enc.num_tokens, enc.dim):
        raise CheckpointError(f"{folder}: saved as {derived.get('num_tokens')} tokens x {derived.get('dim')}, the "
                              f"backbone gives {enc.num_tokens} x {enc.dim}")
    if cfg.backbone == "tiny":
        load_weights(folder, enc)
    enc.eval().requires_grad_(False)
    return enc.to(device)


def patchify(x: torch.Tensor, p: int) -> torch.Tensor:
    """(B, C, H, W) -> (B, N, p*p*C), patches in the row-major order of SigLIP's patch embedding."""
    b, c, h, w = x.shape
    return x.reshape(b, c, h // p, p, w // p, p).permute(0, 2, 4, 3, 5, 1).reshape(b, (h // p) * (w // p), -1)


class MaskedPatchAutoencoder(nn.Module):
    """Pretraining for the tiny φ: hide a random ``mask_ratio`` of the patches (set to grey) and
    reconstruct every patch's pixels from its own output token with a per-token MLP.

    Why this objective: retrieval of subgoal keyframes and logical state estimation both hinge on *where*
    each object is. A per-token decoder forces token i to carry what is in patch i (colour, shape, which
    object, the gripper), so positions survive in the token set; masking forces tokens to also use context
    (an occluded object, the gripper over the drawer). Contrastive objectives (camera-vs-camera, time)
    instead learn invariances, and a small pose change - the difference between two subgoals - is
    exactly what they are trained to ignore. Masked patches count double in the loss.
    """

    def __init__(self, cfg: EncoderConfig, training: EncoderTrainingConfig | None = None):
        super().__init__()
        self.cfg = cfg
        self.encoder = VisionEncoder(cfg, training)
        self.mask_ratio = self.encoder.training_cfg.mask_ratio
        d, out = self.encoder.dim, self.encoder.patch_size ** 2 * 3
        self.decoder = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, 2 * d), nn.GELU(), nn.Linear(2 * d, out))

    def loss(self, images: torch.Tensor, generator: torch.Generator | None = None) -> tuple[torch.Tensor, dict]:
        x = self.encoder.preprocess(images)
        p = self.encoder.patch_size
        g = self.encoder.image_size // p
        mask = torch.rand(x.shape[0], g, g, generator=generator, device=x.device) < self.mask_ratio
        pix_mask = mask.repeat_interleave(p, 1).repeat_interleave(p, 2).unsqueeze(1)
        tokens = self.encoder.forward_pixels(x.masked_fill(pix_mask, 0.0)).tokens
        recon = self.decoder(tokens)
        err = (recon - patchify(x, p)).pow(2).mean(-1)  # (B, N)
        w = 1.0 + mask.flatten(1).float()
        loss = (err * w).sum() / w.sum()
        masked = (err * mask.flatten(1)).sum() / mask.sum().clamp(min=1)
        return loss, {"recon_masked": masked.detach(), "recon_all": err.mean().detach()}
