"""Training of the tiny state estimator on cached φ features and the datasets' logical labels
(``hwm train state``), and its evaluation at subtask boundaries (``hwm eval state``)."""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch

from hwm.data.lerobot_format import DatasetReader
from hwm.errors import HwmError
from hwm.logic.codec import format_atom, parse_state
from hwm.models.common.data_fit import check_fit
from hwm.models.encoder.features import FeatureCache, default_cache_dir
from hwm.models.state.atoms import candidate_atoms
from hwm.models.state.configuration_state import StateConfig, StateTrainingConfig
from hwm.models.state.modeling_state import StateClassifier
from hwm.training.loop import RandomBatches, TrainConfig, Trainer, seed_everything

log = logging.getLogger(__name__)


def boundary_frames(reader: DatasetReader, ep: int) -> list[int]:
    """Frames at subtask boundaries: each subtask's first frame, its keyframes and the last frame."""
    sub = np.asarray(reader.column(ep, "logic.subtask_index"))
    key = np.asarray(reader.column(ep, "logic.keyframe"), dtype=bool)
    first = [0] + [int(i) for i in np.flatnonzero(np.diff(sub)) + 1]
    return sorted(set(first) | {int(i) for i in np.flatnonzero(key)} | {len(sub) - 1})


def load_frames(dataset: str | Path, cache: str | Path | None, cfg: StateConfig, model: StateClassifier,
                stride: int, boundaries_only: bool = False, episodes: Sequence[int] | None = None) -> dict:
    """Tokens (M, C, N, D) fp16, q (M, S), targets (M, A), candidate masks (M, A) and frame ids."""
    reader = DatasetReader(dataset)
    check_fit(reader, state_dim=cfg.state_dim, symbols=cfg.symbols)
    fc = FeatureCache(cache if cache is not None else default_cache_dir(dataset))
    obs, qs, ys, masks, ids = [], [], [], [], []
    cand_cache: dict[str, torch.Tensor] = {}
    for ep in episodes if episodes is not None else range(len(reader)):
        task = reader.episodes[ep]["hwm"].get("task_name")
        if not task:
            raise HwmError(f"{dataset}: episode {ep} has no task name; cannot know its candidate atoms")
        if task not in cand_cache:
            cand_cache[task] = model.candidate_mask(candidate_atoms(task))
        n = reader.episodes[ep]["length"]
        frames = boundary_frames(reader, ep)
        if not boundaries_only:
            frames = sorted(set(range(0, n, stride)) | set(frames))
        states = reader.column(ep, "logic.state")
        q = reader.column(ep, "observation.state")
        idx = torch.as_tensor(frames)
        obs.append(torch.stack([fc.episode_tokens(ep, c)[idx] for c in cfg.cameras], dim=1))
        qs.append(torch.as_tensor(q[frames]))
        for t in frames:
            y = torch.zeros(len(model.atoms))
            for atom in parse_state(states[t]):
                a = format_atom(atom)
                if a in model.atom_index:
                    y[model.atom_index[a]] = 1.0
            ys.append(y)
            masks.append(cand_cache[task])
            ids.append((ep, t, task))
    return {"obs": torch.cat(obs), "q": torch.cat(qs), "y": torch.stack(ys), "mask": torch.stack(masks), "ids": ids}


def train_state(cfg: StateConfig, train: StateTrainingConfig, datasets: Sequence[str | Path], out: str | Path,
                resume: bool = True, max_minutes: float | None = None, checkpoint_every: int = 250,
                val_dataset: str | Path | None = None) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seed_everything(train.seed)  # the initial weights and the statistics' sample, whatever ran before
    sizes = {(FeatureCache(default_cache_dir(d)).num_tokens, FeatureCache(default_cache_dir(d)).dim) for d in datasets}
    if len(sizes) != 1:
        raise HwmError(f"the feature caches of {list(map(str, datasets))} hold φ tokens of different sizes {sizes}")
    ((tokens, dim),) = sizes
    if cfg.encoder_path is None:  # the φ that made the features: what the estimator reads raw images with
        cfg = replace(cfg, encoder_path=FeatureCache(default_cache_dir(datasets[0])).meta["encoder_path"])
    model = StateClassifier(cfg, feature_dim=dim, feature_tokens=tokens, training=train)
    parts = [load_frames(d, None, cfg, model, train.frame_stride) for d in datasets]
    data = {k: torch.cat([p[k] for p in parts]) for k in ("obs", "q", "y", "mask")}
    sample = data["obs"][torch.randperm(len(data["obs"]))[:2000]].float().reshape(-1, dim)
    model.set_stats(sample.mean(0), sample.std(0).clamp(min=1e-4), data["q"].mean(0), data["q"].std(0) + 1e-3)
    val = load_frames(val_dataset, None, cfg, model, 1, boundaries_only=True) if val_dataset else None
    n = len(data["obs"])
    log.info("state estimator: %.2fM parameters, %d frames", sum(p.numel() for p in model.parameters()) / 1e6, n)
    (out / "data_info.json").write_text(json.dumps({"frames": n, "datasets": [str(d) for d in datasets],
                                                    "config": {"model": asdict(cfg), "training": asdict(train)}},
                                                   indent=2))
    tcfg = TrainConfig(steps=train.steps, lr=train.lr, warmup_steps=train.warmup_steps, seed=train.seed,
                       checkpoint_every=checkpoint_every, max_minutes=max_minutes, log_every=10)
    trainer = Trainer(model, tcfg, out)
    if resume and trainer.resume():
        log.info("resumed from step %d", trainer.step)

    g = torch.Generator().manual_seed(train.seed)  # all the stream's randomness: a checkpoint records its state

    def batch() -> dict:
        idx = torch.randint(n, (train.batch_size,), generator=g)
        return {k: data[k][idx] for k in ("obs", "q", "y", "mask")}

    def loss_fn(m, b):
        logits = m(b["obs"].float(), b["q"])
        bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, b["y"], reduction="none")
        mask = b["mask"].float()
        return (bce * mask).sum() / mask.sum(), {}

    def on_checkpoint(tr: Trainer) -> None:
        raw: StateClassifier = tr._raw()
        if val is not None:
            r = evaluate_frames(raw, val)
            tr.history[-1]["val_exact"] = r["exact_structured"]
            log.info("step %d: held-out boundary frames exact %.3f (threshold %.3f), macro F1 %.3f", tr.step,
                     r["exact_structured"], r["exact_threshold"], r["macro_f1"])
        raw.save(out / "model")

    trainer.fit(RandomBatches(batch, g=g), loss_fn, on_checkpoint)
    trainer.plot_curve()
    return out / "model"


@torch.no_grad()
def evaluate_frames(model: StateClassifier, frames: dict) -> dict:
    """Per-atom F1 and exact-state accuracy (structured decoding and plain 0.5 threshold)."""
    from hwm.models.state.atoms import structured_decode

    was = model.training
    model.eval()
    probs = torch.cat([torch.sigmoid(model(frames["obs"][i:i + 256].float(), frames["q"][i:i + 256]))
                       for i in range(0, len(frames["obs"]), 256)])
    model.train(was)
    tp: dict[str, int] = {}
    fp: dict[str, int] = {}
    fn: dict[str, int] = {}
    exact_s = exact_t = 0
    errors = []
    for i, (ep, t, task) in enumerate(frames["ids"]):
        cands = [model.atoms[j] for j in torch.nonzero(frames["mask"][i]).flatten().tolist()]
        p = {c: float(probs[i, model.atom_index[c]]) for c in cands}
        truth = {c for c in cands if frames["y"][i, model.atom_index[c]] > 0}
        pred = set(structured_decode(p, cands))
        thr = {c for c in cands if p[c] >= 0.5}
        exact_s += pred == truth
        exact_t += thr == truth
        if pred != truth and len(errors) < 20:
            errors.append({"episode": ep, "frame": t, "task": task, "missing": sorted(truth - pred),
                           "extra": sorted(pred - truth)})
        for c in cands:
            if c in pred and c in truth:
                tp[c] = tp.get(c, 0) + 1
            elif c in pred:
                fp[c] = fp.get(c, 0) + 1
            elif c in truth:
                fn[c] = fn.get(c, 0) + 1
    f1 = {}
    for c in sorted(set(tp) | set(fp) | set(fn)):
        a, b, d = tp.get(c, 0), fp.get(c, 0), fn.get(c, 0)
        f1[c] = 2 * a / (2 * a + b + d) if (a + b + d) else 1.0
    n = max(1, len(frames["ids"]))
    return {"frames": len(frames["ids"]), "exact_structured": exact_s / n, "exact_threshold": exact_t / n,
            "macro_f1": float(np.mean(list(f1.values()))) if f1 else 1.0, "per_atom_f1": f1,
            "support": {c: tp.get(c, 0) + fn.get(c, 0) for c in f1}, "errors": errors}
