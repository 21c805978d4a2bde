"""``hwm train vla``: flow matching + completion head through the shared trainer (accelerate, AdamW with
warm-up/cosine, EMA, safetensors checkpoints, resume, metrics.jsonl, curve.png, max_minutes).

The usable policy (EMA weights, config, normalization statistics) is written to ``OUT/model`` at every
checkpoint, with validation metrics (flow loss, completion precision/recall/F1) when a validation
dataset is given.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import torch

from hwm.errors import HwmError
from hwm.models.io import CheckpointError
from hwm.models.vla.configuration_vla import VlaConfig
from hwm.models.vla.data_vla import BatchSampler, VlaData, build_data, build_datasets, encode_goals
from hwm.models.vla.modeling_vla import GuidedVLA
from hwm.models.vla.policy_vla import save_policy
from hwm.models.vla.text_vla import build_vocab, parse_action_text, suite_texts
from hwm.training.loop import TrainConfig, Trainer


def prf(pred: np.ndarray, label: np.ndarray) -> dict[str, float]:
    tp = float((pred & label).sum())
    p = tp / max(1.0, float(pred.sum()))
    r = tp / max(1.0, float(label.sum()))
    return {"precision": p, "recall": r, "f1": 2 * p * r / max(1e-9, p + r)}


@torch.no_grad()
def validate(model: GuidedVLA, data: VlaData, goal_tokens: torch.Tensor | None, max_frames: int = 2048,
             seed: int = 0, features=None) -> dict[str, float]:
    """Flow loss (fixed noise), completion-head precision/recall/F1 at p > 0.5 on held-out frames, and the
    grounding and destination heads' errors (cm) where the policy has them."""
    was = model.training
    model.eval()
    cfg = model.cfg
    sampler = BatchSampler(data, cfg, goal_tokens, seed=seed, train=False, features=features)
    rng = np.random.default_rng(seed)
    idx = np.arange(len(data)) if len(data) <= max_frames else np.sort(rng.choice(len(data), max_frames, False))
    gen = torch.Generator().manual_seed(seed)
    losses, ground, preds, dest = [], [], [], []
    for i in range(0, len(idx), 256):
        b = sampler.batch(idx[i:i + 256])
        _, m = model.loss(b, generator=gen)
        losses.append(float(m["flow"]) * len(b["state"]))
        if "ground_cm" in m:
            ground.append(float(m["ground_cm"]) * len(b["state"]))
        if "dest_cm" in m:  # over the places and put-ins only
            n = float(b["destination_mask"].sum())
            dest.append((float(m["dest_cm"]) * n, n))
        preds.append(model.completion_logit(b).numpy() > 0)
    model.train(was)
    out = prf(np.concatenate(preds), data.done[idx])
    extra = {"val_ground_cm": sum(ground) / len(idx)} if ground else {}
    if dest and sum(n for _, n in dest):
        extra["val_dest_cm"] = sum(e for e, _ in dest) / sum(n for _, n in dest)
    return {"val_flow": sum(losses) / len(idx), **{f"val_done_{k}": v for k, v in out.items()}, **extra}


@torch.no_grad()
def grounding_errors(model: GuidedVLA, data: VlaData, goal_tokens: torch.Tensor | None = None,
                     features=None) -> dict[str, dict[str, float]]:
    """Grounding-head error (cm) at the first frame of every subtask, per primitive: the moment the
    target is farthest away and must be found in the image. Also the error of always answering the
    training mean offset of that primitive, the chance level."""
    if data.target is None:
        raise HwmError("the dataset has no logic.target_position column")
    was = model.training
    model.eval()
    sampler = BatchSampler(data, model.cfg, goal_tokens, train=False, features=features)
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
    folder = Path(folder)
    for cfg_file in (folder / "config.json", folder.parent.parent / "run_config.json"):
        if cfg_file.is_file():
            return list(json.loads(cfg_file.read_text()).get("vocab") or [])
    return []


WIDENED_INPUT = "state_proj.weight"  # may grow columns between a source policy and this one


def init_sources(init_from: str) -> list[str]:
    """The folders of an ``init_from`` value: "A" or "A+B+..." (later ones override earlier ones)."""
    folders = [f.strip() for f in init_from.split("+")]
    if not all(folders):
        raise CheckpointError(f"init_from: empty folder name in {init_from!r}")
    return folders


def warm_start(model: GuidedVLA, folder: str | Path) -> int:
    """Copy every tensor of saved policies whose name and shape match; returns how many distinct tensors
    were copied. ``folder`` may be "A+B": A first, then B's matching tensors overwrite A's."""
    names: set[str] = set()
    for f in init_sources(str(folder)):
        names |= _warm_start_one(model, f)
    return len(names)


def _warm_start_one(model: GuidedVLA, folder: str | Path) -> set[str]:
    from safetensors.torch import load_file

    from hwm.models.io import WEIGHTS_FILE

    path = Path(folder) / WEIGHTS_FILE
    if not path.is_file():
        raise CheckpointError(f"init_from: {path} is missing")
    src, own = load_file(str(path)), model.state_dict()
    same = {k: v for k, v in src.items() if k in own and own[k].shape == v.shape}
    if not same:
        raise CheckpointError(f"init_from: no tensor of {path} fits this model")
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
        print(f"warm start: {len(misfits)} tensors change shape and start fresh: {', '.join(misfits[:6])}")
    model.load_state_dict(same, strict=False)
    return set(same)


def _check_run_config(out: Path, cfg: VlaConfig) -> None:
    """Resuming a run with another config is a silent failure waiting to happen: refuse it."""
    saved = out / "run_config.json"
    mine = dataclasses.asdict(cfg)
    if saved.is_file():
        old = json.loads(saved.read_text())
        ignore = {"steps"}  # extending a run is fine
        diff = sorted(k for k in set(old) | set(mine) if k not in ignore and old.get(k) != mine.get(k))
        if diff:
            raise CheckpointError(f"{out} was trained with another config (differs in {diff}); use another --out "
                                  "or --no-resume")
    out.mkdir(parents=True, exist_ok=True)
    saved.write_text(json.dumps(mine, indent=1, sort_keys=True))


def train_vla(cfg: VlaConfig, dataset: str | Path | list, out: str | Path, val_dataset: str | Path | None = None,
              resume: bool = True, max_minutes: float | None = None, checkpoint_every: int = 500,
              cache_dir: str | Path | None = "runs/vla_cache", max_episodes: int | None = None) -> Path:
    out = Path(out)
    datasets = [dataset] if isinstance(dataset, str | Path) else list(dataset)
    if not cfg.vocab and cfg.init_from:  # a warm start keeps its word embeddings' rows: keep its vocabulary
        cfg.vocab = _init_vocab(init_sources(cfg.init_from)[-1])
    if not cfg.vocab:
        from hwm.data.lerobot_format import DatasetReader

        cfg.vocab = build_vocab(suite_texts() + [e["tasks"][0] for d in datasets
                                                 for e in DatasetReader(d).episodes])
    if cfg.triangulate_target and not cfg.camera_geometry:  # the cameras of base.xml: the same in every scene
        from hwm.data.lerobot_format import DatasetReader
        from hwm.sim.env import camera_geometry

        cfg.camera_geometry = camera_geometry(DatasetReader(datasets[0]).episodes[0]["hwm"]["task"], cfg.cameras)
    encoder, enc_fp = None, ""
    if cfg.uses_goal or cfg.image_tokenizer == "phi":
        if not cfg.encoder_path:
            raise HwmError(f"the {cfg.variant} variant with image_tokenizer={cfg.image_tokenizer} needs encoder_path "
                           "(the frozen phi, e.g. runs/encoder/tiny)")
        from hwm.models.encoder.features import encoder_fingerprint
        from hwm.models.encoder.modeling_encoder import load_frozen_encoder

        encoder = load_frozen_encoder(cfg.encoder_path)
        enc_fp = encoder_fingerprint(cfg.encoder_path)
        cfg.goal_dim, cfg.goal_tokens = encoder.dim, encoder.num_tokens
    _check_run_config(out, cfg)
    data = build_datasets(datasets, cfg, cache_dir=cache_dir, max_episodes=max_episodes)
    val = (build_data(val_dataset, cfg, normalizer=data.normalizer, cache_dir=cache_dir, lead_in=False)
           if val_dataset else None)
    goals = encode_goals(data.goal_images, encoder) if cfg.uses_goal else None
    pred_goals = None
    if cfg.goal_pred_mix > 0:  # the VWM's f_pred per training segment, once
        from hwm.models.vla.data_vla import predict_goals
        from hwm.models.vwm.modeling_vwm import VisualWorldModel

        pred_goals = predict_goals(data.pred_queries, goals, encoder, VisualWorldModel.load(cfg.vwm_path))
        data.pred_queries = None  # the first-frame images are no longer needed
    val_goals = encode_goals(val.goal_images, encoder) if (cfg.uses_goal and val is not None) else None
    features = val_features = None
    if cfg.image_tokenizer == "phi":
        from hwm.models.encoder.features import FeatureCache, default_cache_dir

        features = FeatureCache(default_cache_dir(datasets[0]), cfg.encoder_path)
        val_features = FeatureCache(default_cache_dir(val_dataset), cfg.encoder_path) if val_dataset else None
    model = GuidedVLA(cfg)
    if cfg.init_from:
        print(f"warm start from {cfg.init_from}: {warm_start(model, cfg.init_from)} tensors copied")
    tc = TrainConfig(steps=cfg.steps, lr=cfg.lr, weight_decay=cfg.weight_decay, warmup_steps=cfg.warmup_steps,
                     ema_decay=cfg.ema_decay, checkpoint_every=checkpoint_every, seed=cfg.seed,
                     max_minutes=max_minutes, log_every=20)
    # The destination head starts from scratch in a warm-started policy: it learns at its own pace.
    trainer = Trainer(model, tc, out, lr_scales={"destination_": cfg.destination_lr_scale}
                      if cfg.goal_destination else None)
    if resume and trainer.resume():
        print(f"resumed from step {trainer.step}")
    sampler = BatchSampler(data, cfg, goals, seed=cfg.seed + trainer.step, features=features, pred_tokens=pred_goals)
    print(f"vla {cfg.variant}: {model.num_parameters / 1e6:.2f}M parameters, {len(data)} frames "
          f"({len(set(data.episode.tolist()))} episodes), val {len(val) if val else 0} frames")

    def loss_fn(m, batch):
        return m.loss(batch)

    def on_checkpoint(tr: Trainer) -> None:
        raw = tr._raw()
        state = tr.ema_state()
        if val is not None:
            live = {k: v.clone() for k, v in raw.state_dict().items()}
            raw.load_state_dict(state)
            metrics = validate(raw, val, val_goals, features=val_features)
            raw.load_state_dict(live)
            if tr.history:
                tr.history[-1].update(metrics)  # for curve.png
            with (out / "metrics.jsonl").open("a") as f:
                f.write(json.dumps({"step": tr.step, **metrics}) + "\n")
            print(f"step {tr.step}: " + ", ".join(f"{k} {v:.4f}" for k, v in metrics.items()))
        save_policy(out / "model", raw, data.normalizer, state, enc_fp)

    trainer.fit(sampler, loss_fn, on_checkpoint)
    return out / "model"
