"""``hwm train vla``: flow matching + completion head through the shared trainer (accelerate, AdamW with
warm-up/cosine, EMA, safetensors checkpoints, resume, metrics.jsonl, curve.png, max_minutes).

The usable policy (EMA weights, config, normalization statistics) is written to ``OUT/model`` at every
checkpoint, with validation metrics (flow loss, completion precision/recall/F1) when a validation
dataset is given.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hwm.errors import HwmError
from hwm.models.io import CheckpointError
from hwm.models.vla.configuration_vla import (
    VlaConfig,
    VlaDerived,
    VlaInferenceConfig,
    VlaTrainingConfig,
    check_fits,
)
from hwm.models.vla.data_vla import BatchSampler, VlaData, build_data, build_datasets, encode_goals
from hwm.models.vla.modeling_vla import GuidedVLA
from hwm.models.vla.policy_vla import save_policy
from hwm.models.vla.text_vla import build_vocab, parse_action_text, suite_texts
from hwm.training.loop import RandomBatches, TrainConfig, Trainer, seed_everything

log = logging.getLogger(__name__)


def prf(pred: np.ndarray, label: np.ndarray) -> dict[str, float]:
    tp = float((pred & label).sum())
    p = tp / max(1.0, float(pred.sum()))
    r = tp / max(1.0, float(label.sum()))
    return {"precision": p, "recall": r, "f1": 2 * p * r / max(1e-9, p + r)}


@torch.no_grad()
def validate(model: GuidedVLA, data: VlaData, goal_tokens: torch.Tensor | None, training: VlaTrainingConfig,
             max_frames: int = 2048, seed: int = 0, features=None) -> dict[str, float]:
    """Flow loss (fixed noise), completion-head precision/recall/F1 at p > 0.5 on held-out frames, and the
    grounding head's error (cm) where the data has the target column."""
    was = model.training
    model.eval()
    sampler = BatchSampler(data, model.cfg, training, model.derived.vocab, goal_tokens, seed=seed, train=False,
                           features=features)
    rng = np.random.default_rng(seed)
    idx = np.arange(len(data)) if len(data) <= max_frames else np.sort(rng.choice(len(data), max_frames, False))
    gen = torch.Generator().manual_seed(seed)
    losses, ground, preds = [], [], []
    weight = training.grounding_weight if data.target is not None else 0.0
    for i in range(0, len(idx), 256):
        b = sampler.batch(idx[i:i + 256])
        _, m = model.loss(b, training.completion_weight, weight, generator=gen)
        losses.append(float(m["flow"]) * len(b["state"]))
        if "ground_cm" in m:
            ground.append(float(m["ground_cm"]) * len(b["state"]))
        preds.append(model.completion_logit(b).numpy() > 0)
    model.train(was)
    out = prf(np.concatenate(preds), data.done[idx])
    extra = {"val_ground_cm": sum(ground) / len(idx)} if ground else {}
    return {"val_flow": sum(losses) / len(idx), **{f"val_done_{k}": v for k, v in out.items()}, **extra}


@torch.no_grad()
def grounding_errors(model: GuidedVLA, data: VlaData, training: VlaTrainingConfig,
                     goal_tokens: torch.Tensor | None = None, features=None) -> dict[str, dict[str, float]]:
    """Grounding-head error (cm) at the first frame of every subtask, per primitive: the moment the
    target is farthest away and must be found in the image. Also the error of always answering the
    training mean offset of that primitive, the chance level."""
    if data.target is None:
        raise HwmError("the dataset has no logic.target_position column")
    was = model.training
    model.eval()
    sampler = BatchSampler(data, model.cfg, training, model.derived.vocab, goal_tokens, train=False,
                           features=features)
    acts = np.asarray(data.logic_action[:data.n_frames])  # the frames' own rows, not lead-in rows
    first = np.flatnonzero(np.r_[True, (data.episode[1:] != data.episode[:-1]) | (acts[1:] != acts[:-1])])
    preds, kps = [], []
    for i in range(0, len(first), 256):
        preds.append(model.locate_target(sampler.batch(first[i:i + 256])))
        if model.cfg.image_tokenizer == "conv":  # keypoint 0 of the first camera, set by that forward pass
            kps.append(model.image_tok[0].last_keypoints[:, 0])
    pred = torch.cat(preds)
    model.train(was)
    kp_err = None
    if kps and data.target_px is not None:
        kp_err = (torch.cat(kps) - torch.from_numpy(data.target_px[first, 0])).norm(dim=-1).numpy()
        kp_err = kp_err * model.cfg.image_size / 2  # pixels of the policy's image
    true = torch.from_numpy(data.target[first]) * model.cfg.grounding_scale
    err = (pred - true).norm(dim=-1).numpy() * 100
    names = np.array([parse_action_text(data.logic_action[i])[0] for i in first])
    out = {}
    for name in sorted(set(names)):
        sel = names == name
        chance = (true[sel] - true[sel].mean(0)).norm(dim=-1).numpy() * 100
        out[name] = {"n": int(sel.sum()), "median_cm": float(np.median(err[sel])),
                     "chance_median_cm": float(np.median(chance))}
        if kp_err is not None:
            px = torch.from_numpy(data.target_px[first, 0][sel])
            out[name] |= {"keypoint_median_px": float(np.median(kp_err[sel])),
                          "keypoint_chance_px": float(np.median((px - px.mean(0)).norm(dim=-1).numpy()
                                                                * model.cfg.image_size / 2))}
    return out


def _init_vocab(folder: str | Path) -> list[str]:
    """The vocabulary of a policy folder (config.json) or of a checkpoint's run (RUN/run_config.json)."""
    from hwm.models.io import read_config_json

    folder = Path(folder)
    if not folder.is_dir():
        raise CheckpointError(f"init_from: no saved policy at {folder}: the folder does not exist")
    if (folder / "config.json").is_file():
        d = read_config_json(folder)  # checked against its manifest when it is a packaged component
    elif (folder.parent.parent / "run_config.json").is_file():
        run_cfg = folder.parent.parent / "run_config.json"
        try:
            d = json.loads(run_cfg.read_bytes())
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise CheckpointError(f"init_from: {run_cfg}: malformed JSON: {err}") from None
    else:
        return []
    derived = d.get("derived", d) if isinstance(d, dict) else None  # format 2, or a format-1 flat config
    if not isinstance(derived, dict):
        raise CheckpointError(f"init_from: {folder}: the config has no derived values")
    return list(derived.get("vocab") or [])


WIDENED_INPUT = "state_proj.weight"  # may grow columns between a source policy and this one


@dataclasses.dataclass(frozen=True)
class InitSource:
    """One source of a warm start: a policy folder and, optionally, the tensor-name prefixes taken from it."""

    path: str
    only: tuple[str, ...] | None = None  # None: every tensor whose name and shape match

    def takes(self, name: str) -> bool:
        return self.only is None or name.startswith(self.only)


InitFrom = str | list[dict[str, Any]] | list[InitSource]


def init_sources(init_from: InitFrom) -> list[InitSource]:
    """The sources of an ``init_from`` value, in order (later ones override earlier ones): "A" or "A+B+...", or a
    list of {"path": folder, "only": [prefix, ...]} (or :class:`InitSource`)."""
    if isinstance(init_from, str):
        folders = [f.strip() for f in init_from.split("+")]
        if not all(folders):
            raise CheckpointError(f"init_from: empty folder name in {init_from!r}")
        return [InitSource(f) for f in folders]
    if not init_from:
        raise CheckpointError("init_from: an empty list of sources")
    out = []
    for i, item in enumerate(init_from):
        if isinstance(item, InitSource):
            out.append(item)
            continue
        if not isinstance(item, dict) or not isinstance(item.get("path"), str) or not item["path"]:
            raise CheckpointError(f"init_from[{i}]: expected {{'path': folder, 'only': [prefixes]}}, got {item!r}")
        extra = sorted(set(item) - {"path", "only"})
        if extra:
            raise CheckpointError(f"init_from[{i}]: unknown keys {extra} (known: path, only)")
        only = item.get("only")
        if only is not None and (not isinstance(only, list | tuple) or not only
                                 or not all(isinstance(x, str) and x for x in only)):
            raise CheckpointError(f"init_from[{i}].only: expected a non-empty list of tensor-name prefixes, "
                                  f"got {only!r}")
        out.append(InitSource(item["path"], tuple(only) if only is not None else None))
    return out


def vocab_source(init_from: InitFrom) -> str:
    """The source whose vocabulary a warm-started policy keeps: the last one that brings all its tensors (so
    the word embeddings' rows mean the same words), else the last one."""
    sources = init_sources(init_from)
    whole = [s for s in sources if s.only is None]
    return (whole or sources)[-1].path


def warm_start(model: GuidedVLA, init_from: InitFrom | Path) -> int:
    """Copy every tensor of saved policies whose name and shape match; returns how many distinct tensors
    were copied. ``init_from`` may be "A+B" (A first, then B's matching tensors overwrite A's) or a list of
    sources with rules: ``[{"path": A}, {"path": B, "only": ["goal."]}]`` takes B's tensors whose names start
    with "goal." over A's, and every other tensor from A."""
    names: set[str] = set()
    for source in init_sources(str(init_from) if isinstance(init_from, Path) else init_from):
        names |= _warm_start_one(model, source.path, source.only)
    return len(names)


def _warm_start_one(model: GuidedVLA, folder: str | Path, only: tuple[str, ...] | None = None) -> set[str]:
    from hwm.models.io import WEIGHTS_FILE, read_weights

    path = Path(folder) / WEIGHTS_FILE
    if not path.is_file():
        raise CheckpointError(f"init_from: {path} is missing")
    try:
        # The checks of every load: the manifest of a packaged source, a header that parses, the recorded
        # digest, finite weights (a corrupt source would otherwise start the training from garbage).
        src, _ = read_weights(folder)
    except CheckpointError as err:
        raise CheckpointError(f"init_from: {err}") from None
    own = model.state_dict()
    if only is not None:
        src = {k: v for k, v in src.items() if k.startswith(only)}
        if not src:
            raise CheckpointError(f"init_from: no tensor of {path} starts with {list(only)}")
    same = {k: v for k, v in src.items() if k in own and own[k].shape == v.shape}
    if not same:
        raise CheckpointError(f"init_from: no tensor of {path} fits this model"
                              + (f" (of those starting with {list(only)})" if only else ""))
    widened = own.get(WIDENED_INPUT)
    if widened is not None and WIDENED_INPUT in src and WIDENED_INPUT not in same:
        old = src[WIDENED_INPUT]
        if old.dim() == 2 and old.shape[0] == widened.shape[0] and old.shape[1] < widened.shape[1]:
            # More state inputs (command_input): the old columns carry over, the new ones start at zero, so
            # the warm-started policy begins exactly where the source policy was.
            w = torch.zeros_like(widened)
            w[:, : old.shape[1]] = old
            same[WIDENED_INPUT] = w
    misfits = sorted(k for k in src if k in own and own[k].shape != src[k].shape and k not in same)
    if misfits:
        log.warning("warm start: %d tensors change shape and start fresh: %s", len(misfits), ", ".join(misfits[:6]))
    model.load_state_dict(same, strict=False)
    return set(same)


def _check_run_config(out: Path, cfg: VlaConfig, training: VlaTrainingConfig, derived: VlaDerived) -> None:
    """Resuming a run with another config is a silent failure waiting to happen: refuse it."""
    saved = out / "run_config.json"
    mine = {f"model.{k}": v for k, v in dataclasses.asdict(cfg).items()}
    mine |= {f"training.{k}": v for k, v in dataclasses.asdict(training).items()}
    mine |= {f"derived.{k}": v for k, v in dataclasses.asdict(derived).items()}
    if saved.is_file():
        old = json.loads(saved.read_text())
        old = {f"{p}.{k}": v for p, part in old.items() for k, v in part.items()}
        ignore = {"training.steps"}  # extending a run is fine
        diff = sorted(k for k in set(old) | set(mine) if k not in ignore and old.get(k) != mine.get(k))
        if diff:
            raise CheckpointError(f"{out} was trained with another config (differs in {diff}); use another --out "
                                  "or --no-resume")
    out.mkdir(parents=True, exist_ok=True)
    parts = {"model": dataclasses.asdict(cfg), "training": dataclasses.asdict(training),
             "derived": dataclasses.asdict(derived)}
    saved.write_text(json.dumps(parts, indent=1, sort_keys=True))


def derive(cfg: VlaConfig, training: VlaTrainingConfig, datasets: list, encoder_path: str | Path | None
           ) -> VlaDerived:
    """What the network needs from the data and the encoder: the vocabulary (a warm start keeps its source's,
    so its word embeddings' rows mean the same words), the cameras' geometry, phi's token shape."""
    from hwm.data.lerobot_format import DatasetReader

    vocab = _init_vocab(vocab_source(training.init_from)) if training.init_from else []
    if not vocab:
        vocab = build_vocab(suite_texts() + [e["tasks"][0] for d in datasets for e in DatasetReader(d).episodes])
    geometry = None
    if cfg.triangulate_target:  # the cameras of base.xml: the same in every scene
        from hwm.sim.env import camera_geometry

        geometry = camera_geometry(DatasetReader(datasets[0]).episodes[0]["hwm"]["task"], cfg.cameras)
    derived = VlaDerived(vocab=vocab, camera_geometry=geometry)
    if cfg.uses_goal or cfg.image_tokenizer == "phi":
        if not encoder_path:
            raise HwmError(f"the {cfg.variant} variant with image_tokenizer={cfg.image_tokenizer} needs the frozen "
                           "encoder (--encoder, e.g. checkpoints/tiny/encoder)")
        from hwm.models.encoder.modeling_encoder import load_frozen_encoder

        encoder = load_frozen_encoder(encoder_path)
        derived.goal_dim, derived.goal_tokens = encoder.dim, encoder.num_tokens
        derived.encoder_path = str(encoder_path)
    return derived


def train_vla(cfg: VlaConfig, training: VlaTrainingConfig, dataset: str | Path | list, out: str | Path,
              val_dataset: str | Path | None = None, encoder_path: str | Path | None = None,
              inference: VlaInferenceConfig | None = None, resume: bool = True, max_minutes: float | None = None,
              checkpoint_every: int = 500, cache_dir: str | Path | None = "runs/vla_cache",
              max_episodes: int | None = None) -> Path:
    """Train a policy; the usable one (EMA weights) is written to ``OUT/model`` at every checkpoint with
    ``inference`` as its run-time settings."""
    out = Path(out)
    inference = inference or VlaInferenceConfig()
    check_fits(cfg, inference)
    seed_everything(training.seed)  # the initial weights, whatever ran before in this process
    datasets = [dataset] if isinstance(dataset, str | Path) else list(dataset)
    if cfg.triangulate_target and training.grounding_weight <= 0:
        raise HwmError("triangulate_target needs grounding_weight > 0 (the grounding loss puts keypoint 0 on the "
                       "target)")
    training.camera_shifts(cfg.cameras)  # one shift per camera, or one for all
    derived = derive(cfg, training, datasets, encoder_path)
    encoder, enc_fp = None, ""
    if derived.encoder_path:
        from hwm.models.encoder.features import encoder_fingerprint
        from hwm.models.encoder.modeling_encoder import load_frozen_encoder

        encoder = load_frozen_encoder(derived.encoder_path)
        enc_fp = encoder_fingerprint(derived.encoder_path)
    _check_run_config(out, cfg, training, derived)
    need_target = training.grounding_weight > 0
    data = build_datasets(datasets, cfg, cache_dir=cache_dir, max_episodes=max_episodes,
                          lead_in_frames=training.lead_in_frames, need_target=need_target)
    val = (build_data(val_dataset, cfg, normalizer=data.normalizer, cache_dir=cache_dir, need_target=need_target)
           if val_dataset else None)
    goals = encode_goals(data.goal_images, encoder) if cfg.uses_goal else None
    val_goals = encode_goals(val.goal_images, encoder) if (cfg.uses_goal and val is not None) else None
    features = val_features = None
    if cfg.image_tokenizer == "phi":
        from hwm.models.encoder.features import FeatureCache, default_cache_dir

        features = FeatureCache(default_cache_dir(datasets[0]), derived.encoder_path)
        val_features = FeatureCache(default_cache_dir(val_dataset), derived.encoder_path) if val_dataset else None
    model = GuidedVLA(cfg, derived)
    if training.init_from:
        log.info("warm start from %s: %d tensors copied", training.init_from, warm_start(model, training.init_from))
    t = training
    tc = TrainConfig(steps=t.steps, lr=t.lr, weight_decay=t.weight_decay, warmup_steps=t.warmup_steps,
                     ema_decay=t.ema_decay, checkpoint_every=checkpoint_every, seed=t.seed, max_minutes=max_minutes,
                     log_every=20)
    trainer = Trainer(model, tc, out)
    if resume and trainer.resume():
        log.info("resumed from step %d", trainer.step)
    sampler = BatchSampler(data, cfg, training, derived.vocab, goals, seed=t.seed, features=features)
    # The frames drawn (sampler.rng) and their image shifts and colour jitter (sampler.gen): a checkpoint records
    # both generators, so a resumed run draws what an uninterrupted one would.
    batches = RandomBatches(sampler.__next__, rng=sampler.rng, gen=sampler.gen)
    log.info("vla %s: %.2fM parameters, %d frames (%d episodes), val %d frames", cfg.variant,
             model.num_parameters / 1e6, len(data), len(set(data.episode.tolist())), len(val) if val else 0)

    def loss_fn(m, batch):
        return m.loss(batch, t.completion_weight, t.grounding_weight)

    def on_checkpoint(tr: Trainer) -> None:
        raw = tr._raw()
        state = tr.ema_state()
        if val is not None:
            live = {k: v.clone() for k, v in raw.state_dict().items()}
            raw.load_state_dict(state)
            metrics = validate(raw, val, val_goals, training, features=val_features)
            raw.load_state_dict(live)
            if tr.history:
                tr.history[-1].update(metrics)  # for curve.png
            with (out / "metrics.jsonl").open("a") as f:
                f.write(json.dumps({"step": tr.step, **metrics}) + "\n")
            log.info("step %d: %s", tr.step, ", ".join(f"{k} {v:.4f}" for k, v in metrics.items()))
        save_policy(out / "model", raw, data.normalizer, training, inference, state, enc_fp)

    trainer.fit(batches, loss_fn, on_checkpoint)
    return out / "model"
