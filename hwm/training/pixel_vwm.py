"""Training of the pixel-level visual world model on the goal camera's frames (``hwm train vwm-pixel``)."""

from __future__ import annotations

import json
import logging
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from hwm.data.lerobot_format import DatasetReader
from hwm.models.vwm.configuration_pixel import PixelConfig, PixelTrainingConfig
from hwm.models.vwm.data_vwm import subtasks
from hwm.models.vwm.pixel_vwm import PixelSubgoalGenerator, resize
from hwm.training.loop import RandomBatches, TrainConfig, Trainer, seed_everything

log = logging.getLogger(__name__)


def train_pixel(cfg: PixelConfig, train: PixelTrainingConfig, dataset: str | Path, out: str | Path,
                resume: bool = True, max_minutes: float | None = None, checkpoint_every: int = 250) -> Path:
    """L1 regression of the subgoal image from obs_m, the text of a_{m+1} and X_{m+1}, and q_m."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seed_everything(train.seed)  # the initial weights, whatever ran before in this process
    reader = DatasetReader(dataset)
    items = subtasks(reader)
    videos = {ep: torch.from_numpy(reader.video(ep, cfg.goal_camera)).permute(0, 3, 1, 2) for ep in range(len(reader))}
    qs = {ep: reader.column(ep, "observation.state") for ep in range(len(reader))}
    model = PixelSubgoalGenerator(cfg, train)
    n_params = sum(p.numel() for p in model.parameters())
    log.info("pixel vwm: %.2fM parameters, %d subtasks", n_params / 1e6, len(items))
    (out / "data_info.json").write_text(json.dumps({"subtasks": len(items), "dataset": str(dataset),
                                                    "parameters": n_params,
                                                    "config": {"model": asdict(cfg), "training": asdict(train)}},
                                                   indent=2))
    tcfg = TrainConfig(steps=train.steps, lr=train.lr, warmup_steps=train.warmup_steps, seed=train.seed,
                       checkpoint_every=checkpoint_every, max_minutes=max_minutes, log_every=10)
    trainer = Trainer(model, tcfg, out)
    if resume and trainer.resume():
        log.info("resumed from step %d", trainer.step)

    rng = np.random.default_rng(train.seed)  # all the stream's randomness: a checkpoint records its state

    def batch() -> dict:
        picks = [items[i] for i in rng.integers(len(items), size=train.batch_size)]
        ts = [s.first if rng.random() < train.first_frame_fraction else int(rng.integers(s.first, s.goal + 1))
              for s in picks]
        obs = torch.stack([videos[s.episode][t] for s, t in zip(picks, ts, strict=True)]).float() / 255
        goal = torch.stack([videos[s.episode][s.goal] for s in picks]).float() / 255
        q = torch.as_tensor(np.stack([qs[s.episode][t] for s, t in zip(picks, ts, strict=True)]))
        return {"obs": resize(obs, cfg.image_size), "goal": resize(goal, cfg.image_size), "q": q,
                "text_ids": model.encode_text([s.action for s in picks], [s.state for s in picks])}

    def loss_fn(m, b):
        pred = m(b["obs"], b["q"], b["text_ids"])
        return (pred - b["goal"]).abs().mean(), {}

    trainer.fit(RandomBatches(batch, rng=rng), loss_fn, lambda tr: tr._raw().save(out / "model"))
    trainer.plot_curve()
    return out / "model"
