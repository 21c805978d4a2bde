"""Training of the visual world model on cached φ features (``hwm train vwm``)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from hwm.errors import HwmError
from hwm.evaluation.vwm import retrieval_hits
from hwm.models.vwm.configuration_vwm import VwmConfig
from hwm.models.vwm.data_vwm import SubtaskData, SubtaskMix
from hwm.models.vwm.modeling_vwm import VisualWorldModel
from hwm.training.loop import TrainConfig, Trainer


def train_vwm(cfg: VwmConfig, dataset: str | Path | Sequence[str | Path], out: str | Path,
              cache: str | Path | None = None,
              val_dataset: str | Path | None = None, val_cache: str | Path | None = None, resume: bool = True,
              max_minutes: float | None = None, checkpoint_every: int = 250) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    datasets = [dataset] if isinstance(dataset, (str, Path)) else list(dataset)
    if cache is not None and len(datasets) > 1:
        raise HwmError("--cache names one feature cache; with several datasets each uses its own DATA/features/phi")
    data = SubtaskMix([SubtaskData(d, cache, cfg.obs_cameras, cfg.goal_camera) for d in datasets])
    model = VisualWorldModel(cfg)
    if data.cache.dim != cfg.feature_dim or data.cache.num_tokens != cfg.feature_tokens:
        raise HwmError(f"features in {data.cache.path} are {data.cache.num_tokens} x {data.cache.dim}, the vwm "
                       f"config expects {cfg.feature_tokens} x {cfg.feature_dim} (--set feature_tokens=... "
                       "feature_dim=...)")
    model.set_stats(**data.stats())
    info = {"subtasks": len(data.items), "episodes": data.num_episodes, "parameters": model.num_parameters,
            "dataset": ",".join(str(d) for d in datasets), "encoder": data.cache.meta["encoder_path"],
            "encoder_sha256": data.cache.meta["encoder_sha256"], "config": asdict(cfg)}
    (out / "data_info.json").write_text(json.dumps(info, indent=2))
    print(f"vwm: {model.num_parameters / 1e6:.2f}M parameters, {len(data.items)} subtasks of "
          f"{data.num_episodes} episodes")
    val = None
    if val_dataset is not None:
        vdata = SubtaskData(val_dataset, val_cache, cfg.obs_cameras, cfg.goal_camera)
        # whole episodes (retrieval is among an episode's subtasks), about 128 subtasks
        eps = sorted({s.episode for s in vdata.items})
        keep = set(eps[:max(1, round(128 * len(eps) / len(vdata.items)))])
        val_items = [s for s in vdata.items if s.episode in keep]
        val = vdata.batch([(s, s.first) for s in val_items], model)
    tcfg = TrainConfig(steps=cfg.steps, lr=cfg.lr, warmup_steps=cfg.warmup_steps, seed=cfg.seed,
                       checkpoint_every=checkpoint_every, max_minutes=max_minutes, log_every=10, ema_decay=0.0)
    trainer = Trainer(model, tcfg, out)
    if resume and trainer.resume():
        print(f"resumed from step {trainer.step}")

    def on_checkpoint(tr: Trainer) -> None:
        raw: VisualWorldModel = tr._raw()
        if val is not None:
            raw.eval()
            with torch.no_grad():
                torch.manual_seed(0)
                _, m = raw.loss(val)
                pred = raw.predict(val["obs"], val["q"], val["text_ids"], generator=torch.Generator().manual_seed(0))
                zp, zg = raw.standardize(pred), raw.standardize(val["goal"])
                cos = torch.nn.functional.cosine_similarity(zp.flatten(1), zg.flatten(1)).mean()
                top1 = float(np.mean(retrieval_hits(zp, zg, [s.episode for s in val_items])))
            raw.train()
            tr.history[-1] |= {"val_flow": float(m["flow"]), "val_swd": float(m["swd"]), "val_retrieval": top1}
            ground = f" target error {float(m['ground_cm']):.1f} cm" if "ground_cm" in m else ""
            ground += f" target cell found {float(m['locate_acc']):.0%}" if "locate_acc" in m else ""
            print(f"step {tr.step}: val flow {float(m['flow']):.4f} swd {float(m['swd']):.4f} "
                  f"cos(f_pred, f_goal) {float(cos):.3f} retrieval top-1 {top1:.1%}{ground}")
        raw.save(out / "model")

    trainer.fit(data.sample_batches(cfg.batch_size, cfg.first_frame_fraction, model, cfg.seed),
                lambda m, b: m.loss(b), on_checkpoint)
    trainer.plot_curve()
    return out / "model"
