"""Self-supervised pretraining of the tiny encoder φ on simulator frames (``hwm train encoder``).

Frames of both cameras from one or more datasets are decoded once into memory (uint8; every
``frame_stride``-th frame, which neighbours nearly repeat), and the masked-patch autoencoder of
:mod:`modeling_encoder` trains through the shared trainer. The frozen encoder is written to ``OUT/model``
at every checkpoint, so a run stopped by ``--max-minutes`` still leaves a usable φ.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator, Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from hwm.data.lerobot_format import DatasetReader
from hwm.errors import HwmError
from hwm.models.encoder.configuration_encoder import EncoderConfig, EncoderTrainingConfig
from hwm.models.encoder.modeling_encoder import MaskedPatchAutoencoder
from hwm.training.loop import PlannedBatches, TrainConfig, Trainer, seed_everything

log = logging.getLogger(__name__)


def load_frames(datasets: Sequence[str | Path], frame_stride: int = 2, max_episodes: int | None = None) -> torch.Tensor:
    """(M, 3, H, W) uint8 frames of every camera of the given datasets."""
    out: list[np.ndarray] = []
    for root in datasets:
        reader = DatasetReader(root)
        n = len(reader) if max_episodes is None else min(max_episodes, len(reader))
        for ep in range(n):
            for cam in reader.cameras:
                out.append(reader.video(ep, cam)[::frame_stride])
    if not out:
        raise HwmError(f"no frames in {list(map(str, datasets))}")
    frames = np.concatenate(out)
    return torch.from_numpy(frames).permute(0, 3, 1, 2).contiguous()


def _batches(frames: torch.Tensor, batch_size: int, seed: int) -> PlannedBatches:
    """Endless epochs of full batches in a seeded random order; resumed by drawing the orders again."""
    if len(frames) < batch_size:
        raise HwmError(f"{len(frames)} frames do not fill one batch of {batch_size}")

    def plans() -> Iterator[torch.Tensor]:
        g = torch.Generator().manual_seed(seed)
        while True:
            for idx in torch.randperm(len(frames), generator=g).split(batch_size):
                if len(idx) == batch_size:
                    yield idx

    return PlannedBatches(plans(), lambda idx: frames[idx])


def train_encoder(cfg: EncoderConfig, train: EncoderTrainingConfig, datasets: Sequence[str | Path], out: str | Path,
                  resume: bool = True, max_minutes: float | None = None, checkpoint_every: int = 200,
                  frame_stride: int = 2, max_episodes: int | None = None) -> Path:
    if cfg.backbone != "tiny":
        raise HwmError("only the tiny encoder is pretrained here; a pretrained SigLIP is used as is "
                       "(save its config with `hwm train encoder --preset paper --steps 0`)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seed_everything(train.seed)  # the initial weights, whatever ran before in this process
    model = MaskedPatchAutoencoder(cfg, train)
    if train.steps <= 0:
        return model.encoder.save(out / "model")
    frames = load_frames(datasets, frame_stride, max_episodes)
    n_params = sum(p.numel() for p in model.encoder.parameters())
    info = {"frames": len(frames), "datasets": [str(d) for d in datasets], "encoder_parameters": n_params,
            "config": {"model": asdict(cfg), "training": asdict(train)}}
    (out / "data_info.json").write_text(json.dumps(info, indent=2))
    log.info("encoder: %.2fM parameters, %d frames, %d tokens x %d", n_params / 1e6, len(frames),
             model.encoder.num_tokens, model.encoder.dim)
    val = frames[torch.randperm(len(frames), generator=torch.Generator().manual_seed(123))[:128]]
    tcfg = TrainConfig(steps=train.steps, lr=train.lr, warmup_steps=train.warmup_steps, seed=train.seed,
                       checkpoint_every=checkpoint_every, max_minutes=max_minutes, log_every=10)
    trainer = Trainer(model, tcfg, out)
    if resume and trainer.resume():
        log.info("resumed from step %d", trainer.step)

    def loss_fn(m, batch):
        return m.loss(batch)

    def on_checkpoint(tr: Trainer) -> None:
        raw: MaskedPatchAutoencoder = tr._raw()
        raw.eval()
        with torch.no_grad():
            _, metrics = raw.loss(val, generator=torch.Generator().manual_seed(0))
        raw.train()
        tr.history[-1]["val_recon_masked"] = float(metrics["recon_masked"])
        log.info("step %d: val masked-patch MSE %.4f", tr.step, float(metrics["recon_masked"]))
        raw.encoder.save(out / "model")

    trainer.fit(_batches(frames, train.batch_size, train.seed), loss_fn, on_checkpoint)
    trainer.plot_curve()
    return out / "model"
