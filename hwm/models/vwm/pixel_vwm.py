"""Pixel-level variant of the visual world model (the paper's Stable-Diffusion ablation row).

A small conditional image generator predicts the subgoal *image* g^{m+1} (goal camera, 128 px) from obs_m's
image, the text of a_{m+1} and X_{m+1}, and q_m; the frozen φ of the generated image is then the goal
feature. The generator is a U-Net (three stride-2 levels) whose blocks are FiLM-modulated by the condition;
it outputs a change added to obs_m and trains with an L1 loss. It is a deterministic regressor, not a
diffusion model: on these CPUs a 128 px diffusion model would not train in the budget, and a regressor is
the stronger (sharper at the mean) choice for a one-sample comparison. Measured against the latent model
in docs/vwm.md.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from hwm.models.common.legacy import legacy_converter
from hwm.models.io import CheckpointError, load_parts, load_weights, save_parts, save_weights
from hwm.models.vwm.configuration_pixel import CLASSES, DERIVED, REMOVED, PixelConfig, PixelTrainingConfig
from hwm.models.vwm.text_vwm import SymbolTokenizer

_LEGACY = legacy_converter(CLASSES, DERIVED, REMOVED)


class _Block(nn.Module):
    def __init__(self, cin: int, cout: int, cond: int, stride: int = 1, up: bool = False):
        super().__init__()
        conv = nn.ConvTranspose2d if up else nn.Conv2d
        k = 4 if stride == 2 else 3
        self.conv1 = conv(cin, cout, k, stride, 1)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1)
        self.norm1, self.norm2 = nn.GroupNorm(4, cout), nn.GroupNorm(4, cout)
        self.film = nn.Linear(cond, 2 * cout)

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        h = F.silu(self.norm1(self.conv1(x)))
        scale, shift = self.film(c)[:, :, None, None].chunk(2, dim=1)
        return F.silu(self.norm2(self.conv2(h)) * (1 + scale) + shift)


class PixelSubgoalGenerator(nn.Module):
    """``training`` is kept so that a saved model records how it was trained."""

    def __init__(self, cfg: PixelConfig, training: PixelTrainingConfig | None = None):
        super().__init__()
        self.cfg = cfg
        self.training_cfg = training or PixelTrainingConfig()
        self.tokenizer = SymbolTokenizer()
        c, d = cfg.channels, cfg.cond_dim
        self.text = nn.Embedding(len(self.tokenizer), d, padding_idx=self.tokenizer.pad_id)
        self.text_pos = nn.Parameter(torch.randn(cfg.max_text_tokens, d) * 0.02)
        self.cond = nn.Sequential(nn.Linear(2 * d + cfg.state_dim, d), nn.SiLU(), nn.Linear(d, d))
        self.stem = _Block(3, c[0], d)
        self.down = nn.ModuleList([_Block(c[i], c[i + 1], d, 2) for i in range(len(c) - 1)] +
                                  [_Block(c[-1], c[-1], d, 2)])
        self.mid = _Block(c[-1], c[-1], d)
        ups = [c[-1], *reversed(c)]  # e.g. 96 -> 96 -> 48 -> 24
        self.up = nn.ModuleList([_Block(2 * ups[i], ups[i + 1], d, 2, up=True) for i in range(len(c))])
        self.out = nn.Conv2d(2 * c[0], 3, 3, 1, 1)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)  # starts as "the goal is the current image"

    def encode_text(self, actions: list[str], states: list[str]) -> torch.Tensor:
        ids = [self.tokenizer.encode(a, s, self.cfg.max_text_tokens) for a, s in zip(actions, states, strict=True)]
        n = max(len(i) for i in ids)
        return torch.tensor([i + [self.tokenizer.pad_id] * (n - len(i)) for i in ids], dtype=torch.long)

    def forward(self, obs: torch.Tensor, q: torch.Tensor, text_ids: torch.Tensor) -> torch.Tensor:
        """obs (B, 3, H, W) float in [0, 1] -> predicted subgoal image (B, 3, H, W) in [0, 1]."""
        e = self.text(text_ids) + self.text_pos[: text_ids.shape[1]]
        m = (text_ids != self.tokenizer.pad_id).float().unsqueeze(-1)
        mean = (e * m).sum(1) / m.sum(1).clamp(min=1)
        # the action's own tokens (first ones) matter most: keep them apart from the state's average
        act = e[:, :6].mean(1)
        c = self.cond(torch.cat([mean, act, q], dim=-1))
        x = obs * 2 - 1
        h0 = self.stem(x, c)
        skips, h = [h0], h0
        for blk in self.down:
            h = blk(h, c)
            skips.append(h)
        h = self.mid(h, c)
        for blk in self.up:
            h = blk(torch.cat([h, skips.pop()], dim=1), c)
        delta = self.out(torch.cat([h, skips.pop()], dim=1))
        return (obs + delta).clamp(0, 1)

    def save(self, folder: str | Path) -> Path:
        save_parts(folder, self.cfg.type, {"model": self.cfg, "training": self.training_cfg},
                   {"vocab_size": len(self.tokenizer)})
        save_weights(folder, self)
        return Path(folder)

    @classmethod
    def load(cls, folder: str | Path) -> PixelSubgoalGenerator:
        folder = Path(folder)
        if not folder.exists():
            raise CheckpointError(f"no pixel-level vwm at {folder} (train one with `hwm train vwm-pixel`)")
        if not (folder / "config.json").is_file() and (folder / "model/config.json").is_file():
            folder = folder / "model"
        parts, derived = load_parts(folder, PixelConfig.type, CLASSES, legacy=_LEGACY)
        model = cls(parts["model"], parts["training"])
        if derived.get("vocab_size", len(model.tokenizer)) != len(model.tokenizer):
            raise CheckpointError(f"{folder}: trained with {derived['vocab_size']} symbols, this hwm has "
                                  f"{len(model.tokenizer)}")
        load_weights(folder, model)
        return model.eval()


def resize(x: torch.Tensor, size: int) -> torch.Tensor:
    """Images (B, 3, H, W) resized to size x size (bilinear, antialiased) unless they already are."""
    return x if x.shape[-1] == size else F.interpolate(x, size=(size, size), mode="bilinear", antialias=True)
