"""Training of the visual world model on cached φ features (``hwm train vwm``)."""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from hwm.data.lerobot_format import DatasetReader
from hwm.errors import HwmError
from hwm.models.common.data_fit import check_fit
from hwm.models.vwm.configuration_vwm import VwmConfig, VwmInferenceConfig, VwmTrainingConfig
from hwm.models.vwm.data_vwm import SubtaskData, SubtaskMix
from hwm.models.vwm.metrics_vwm import retrieval_hits
from hwm.models.vwm.modeling_vwm import VisualWorldModel
from hwm.training.loop import RandomBatches, TrainConfig, Trainer, seed_everything

log = logging.getLogger(__name__)


def warm_start(model: VisualWorldModel, folder: str | Path) -> None:
    """Copy a saved model's weights and feature statistics into ``model`` (same config and feature shape): the
    statistics stay those the weights were trained with, not the new data's."""
    from hwm.models.io import CheckpointError

    src = VisualWorldModel.load(folder)
    if src.cfg != model.cfg:
        diff = sorted(k for k, v in asdict(model.cfg).items() if asdict(src.cfg).get(k) != v)
        raise CheckpointError(f"init_from: {folder} has another model config (differs in {diff}); a warm start "
                              "needs the same one")
    ours, theirs = model.state_dict(), src.state_dict()
    bad = sorted(k for k in ours if k not in theirs or theirs[k].shape != ours[k].shape)
    if bad:
        raise CheckpointError(f"init_from: {folder}: weights that do not fit this model (features of another "
                              f"encoder?): {bad[:4]}")
    model.load_state_dict({k: theirs[k].to(ours[k].dtype) for k in ours})
    log.info("vwm: warm start from %s", folder)


def train_vwm(cfg: VwmConfig, train: VwmTrainingConfig, dataset: str | Path | Sequence[str | Path], out: str | Path,
              cache: str | Path | None = None, val_dataset: str | Path | None = None,
              val_cache: str | Path | None = None, resume: bool = True, max_minutes: float | None = None,
              checkpoint_every: int = 250, inference: VwmInferenceConfig | None = None) -> Path:
    """Train on the φ features of ``dataset`` (their token size becomes the model's, under ``derived``)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seed_everything(train.seed)  # the initial weights, whatever ran before in this process
    datasets = [dataset] if isinstance(dataset, (str, Path)) else list(dataset)
    if cache is not None and len(datasets) > 1:
        raise HwmError("--cache names one feature cache; with several datasets each uses its own DATA/features/phi")
    for d in datasets:
        check_fit(DatasetReader(d), state_dim=cfg.state_dim, symbols=cfg.symbols)
    data = SubtaskMix([SubtaskData(d, cache, cfg.obs_cameras, cfg.goal_camera) for d in datasets])
    model = VisualWorldModel(cfg, feature_dim=data.cache.dim, feature_tokens=data.cache.num_tokens, training=train,
                             inference=inference)
    model.set_stats(**data.stats())
    if train.init_from:
        warm_start(model, train.init_from)
    info = {"subtasks": len(data.items), "episodes": data.num_episodes, "parameters": model.num_parameters,
            "dataset": ",".join(str(d) for d in datasets), "encoder": data.cache.meta["encoder_path"],
            "encoder_sha256": data.cache.meta["encoder_sha256"],
            "config": {"model": asdict(cfg), "training": asdict(train)}}
    (out / "data_info.json").write_text(json.dumps(info, indent=2))
    log.info("vwm: %.2fM parameters, %d subtasks of %d episodes", model.num_parameters / 1e6, len(data.items),
             data.num_episodes)
    val = None
    if val_dataset is not None:
        vdata = SubtaskData(val_dataset, val_cache, cfg.obs_cameras, cfg.goal_camera)
        # whole episodes (retrieval is among an episode's subtasks), about 128 subtasks
        eps = sorted({s.episode for s in vdata.items})
        keep = set(eps[:max(1, round(128 * len(eps) / len(vdata.items)))])
        val_items = [s for s in vdata.items if s.episode in keep]
        val = vdata.batch([(s, s.first) for s in val_items], model)
    tcfg = TrainConfig(steps=train.steps, lr=train.lr, warmup_steps=train.warmup_steps, seed=train.seed,
                       checkpoint_every=checkpoint_every, max_minutes=max_minutes, log_every=10, ema_decay=0.0)
    trainer = Trainer(model, tcfg, out)
    if resume and trainer.resume():
        log.info("resumed from step %d", trainer.step)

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
            log.info("step %d: val flow %.4f swd %.4f cos(f_pred, f_goal) %.3f retrieval top-1 %.1f%%%s", tr.step,
                     float(m["flow"]), float(m["swd"]), float(cos), 100 * top1, ground)
        raw.save(out / "model")

    # The sampler draws each batch afresh from this generator (numpy's default_rng passes a Generator through):
    # its state is the stream's position, recorded in every checkpoint.
    rng = np.random.default_rng(train.seed)
    stream = data.sample_batches(train.batch_size, train.first_frame_fraction, model, rng)
    trainer.fit(RandomBatches(lambda: next(stream), rng=rng), lambda m, b: m.loss(b), on_checkpoint)
    trainer.plot_curve()
    return out / "model"
