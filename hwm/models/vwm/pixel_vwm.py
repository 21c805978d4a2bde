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

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hwm.models.common.presets import pick_preset
from hwm.models.io import CheckpointError, load_config, load_weights, save_config, save_weights
from hwm.models.vwm.text_vwm import SymbolTokenizer
from hwm.training.loop import TrainConfig, Trainer


@dataclass
class PixelConfig:
    type: ClassVar[str] = "vwm_pixel"
    format_version: ClassVar[int] = 1

    image_size: int = 128
    channels: list[int] = field(default_factory=lambda: [24, 48, 96])
    cond_dim: int = 128
    state_dim: int = 5
    max_text_tokens: int = 96
    goal_camera: str = "observation.images.agentview"
    steps: int = 3000
    batch_size: int = 32
    lr: float = 2e-3
    warmup_steps: int = 100
    first_frame_fraction: float = 0.5
    seed: int = 0


PIXEL_PRESETS = {
    "micro": PixelConfig(image_size=32, channels=[8, 16, 16], cond_dim=16, steps=30, batch_size=4, warmup_steps=2),
    "tiny": PixelConfig(),
}


def pixel_preset(name: str, **overrides) -> PixelConfig:
    return pick_preset(PIXEL_PRESETS, name, overrides, "pixel-vwm")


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
    def __init__(self, cfg: PixelConfig):
        super().__init__()
        self.cfg = cfg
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
        save_config(folder, self.cfg)
        save_weights(folder, self)
        return Path(folder)

    @classmethod
    def load(cls, folder: str | Path) -> PixelSubgoalGenerator:
        folder = Path(folder)
        if not folder.exists():
            raise CheckpointError(f"no pixel-level vwm at {folder} (train one with `hwm train vwm-pixel`)")
        if not (folder / "config.json").is_file() and (folder / "model/config.json").is_file():
            folder = folder / "model"
        model = cls(load_config(folder, PixelConfig))
        load_weights(folder, model)
        return model.eval()


def _resize(x: torch.Tensor, size: int) -> torch.Tensor:
    return x if x.shape[-1] == size else F.interpolate(x, size=(size, size), mode="bilinear", antialias=True)


def train_pixel(cfg: PixelConfig, dataset: str | Path, out: str | Path, resume: bool = True,
                max_minutes: float | None = None, checkpoint_every: int = 250) -> Path:
    from hwm.data.lerobot_format import DatasetReader
    from hwm.models.vwm.data_vwm import subtasks

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    reader = DatasetReader(dataset)
    items = subtasks(reader)
    videos = {ep: torch.from_numpy(reader.video(ep, cfg.goal_camera)).permute(0, 3, 1, 2) for ep in range(len(reader))}
    qs = {ep: reader.column(ep, "observation.state") for ep in range(len(reader))}
    model = PixelSubgoalGenerator(cfg)
    n_params = sum(p.numel() for p in model.parameters())
    print(f"pixel vwm: {n_params / 1e6:.2f}M parameters, {len(items)} subtasks")
    (out / "data_info.json").write_text(json.dumps({"subtasks": len(items), "dataset": str(dataset),
                                                    "parameters": n_params, "config": asdict(cfg)}, indent=2))
    tcfg = TrainConfig(steps=cfg.steps, lr=cfg.lr, warmup_steps=cfg.warmup_steps, seed=cfg.seed,
                       checkpoint_every=checkpoint_every, max_minutes=max_minutes, log_every=10)
    trainer = Trainer(model, tcfg, out)
    if resume and trainer.resume():
        print(f"resumed from step {trainer.step}")

    def batches():
        rng = np.random.default_rng(cfg.seed)
        while True:
            picks = [items[i] for i in rng.integers(len(items), size=cfg.batch_size)]
            ts = [s.first if rng.random() < cfg.first_frame_fraction else int(rng.integers(s.first, s.goal + 1))
                  for s in picks]
            obs = torch.stack([videos[s.episode][t] for s, t in zip(picks, ts, strict=True)]).float() / 255
            goal = torch.stack([videos[s.episode][s.goal] for s in picks]).float() / 255
            q = torch.as_tensor(np.stack([qs[s.episode][t] for s, t in zip(picks, ts, strict=True)]))
            yield {"obs": _resize(obs, cfg.image_size), "goal": _resize(goal, cfg.image_size), "q": q,
                   "text_ids": model.encode_text([s.action for s in picks], [s.state for s in picks])}

    def loss_fn(m, b):
        pred = m(b["obs"], b["q"], b["text_ids"])
        return (pred - b["goal"]).abs().mean(), {}

    trainer.fit(batches(), loss_fn, lambda tr: tr._raw().save(out / "model"))
    trainer.plot_curve()
    return out / "model"
