"""``hwm train vla-destination``: fit an H-WM policy's destination head on the visual world model's subgoals.

The destination head (``VlaConfig.goal_destination``) learns during ``hwm train vla`` from the true f_goal, phi of
the demonstration's keyframe. At run time it reads f_pred, which the visual world model predicts and which holds the
same spot less sharply: in session 27 a head trained on f_goal was 1.6 cm off on held-out f_goal and 6.4 cm off on
f_pred of the same places. This refits the head alone, on both kinds of subgoal, so that the point the policy
follows is as good from f_pred as the policy learned to expect; every other weight of the policy stays as it was.

The pairs come from demonstrations: for every place / put-in segment, f_goal = phi(its keyframe), f_pred = VWM(phi of
its first frame per camera, q, a_{m+1}, X_{m+1}) (the runtime's query, seed 0), the start tokens = phi(the first agent
view frame), and where the object is at the segment's last frame.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from hwm.errors import HwmError
from hwm.models.vla.data_vla import GOAL_CAMERA, PLACE_PRIMITIVES, TARGET_KEY


@dataclass
class DestinationPairs:
    goal: torch.Tensor  # [P, N, D] f_goal
    pred: torch.Tensor  # [P, N, D] f_pred
    start: torch.Tensor  # [P, N, D] phi of the segment's first agent-view frame
    destination: torch.Tensor  # [P, 3] where the object ends, world metres
    episode: np.ndarray  # [P] episode id, unique over the datasets
    held_out: np.ndarray  # [P] bool: from the last ``val_fraction`` of its dataset's episodes
    action: list[str]  # [P] the segment's a_{m+1}

    def __len__(self) -> int:
        return len(self.destination)


def collect_pairs(datasets: list[str | Path], encoder, vwm, max_episodes: int | None = None,
                  val_fraction: float = 0.2) -> DestinationPairs:
    """Every place / put-in of the datasets' episodes (the first ``max_episodes`` of each) as a pair; those of the
    last ``val_fraction`` of each dataset's episodes are marked held out."""
    from hwm.data.lerobot_format import DatasetReader

    cams = list(vwm.cfg.obs_cameras)
    if GOAL_CAMERA not in cams:
        raise HwmError(f"the visual world model reads {cams}: the destination head needs {GOAL_CAMERA} among them")
    out: dict[str, list] = {k: [] for k in ("goal", "pred", "start", "dest", "ep", "act", "held")}
    base = 0
    for root in datasets:
        reader = DatasetReader(root)
        if TARGET_KEY not in reader.info["features"]:
            raise HwmError(f"{reader.root} has no {TARGET_KEY} column: regenerate it with `hwm data generate`")
        n = len(reader) if max_episodes is None else min(max_episodes, len(reader))
        for ep in tqdm(range(n), desc=f"pairs {Path(root).name}", dynamic_ncols=True):
            sub = np.asarray(reader.column(ep, "logic.subtask_index"))
            acts = reader.column(ep, "logic.action")
            key = np.asarray(reader.column(ep, "logic.keyframe"), dtype=bool)
            states = reader.column(ep, "logic.state")
            q = np.asarray(reader.column(ep, "observation.state"), dtype=np.float32)
            world = np.asarray(reader.column(ep, TARGET_KEY), dtype=np.float32)
            videos = None
            for m in np.unique(sub):
                frames = np.flatnonzero(sub == m)
                first, last = int(frames[0]), int(frames[-1])
                if not acts[first].startswith(PLACE_PRIMITIVES):
                    continue
                if videos is None:
                    videos = {c: reader.video(ep, c) for c in cams}
                keys = frames[key[frames]]
                g = int(keys[-1] if len(keys) else last)
                imgs = np.stack([videos[c][first] for c in cams] + [videos[GOAL_CAMERA][g]])
                with torch.no_grad():
                    tok = encoder.encode(torch.from_numpy(imgs).permute(0, 3, 1, 2)).tokens.float()
                    obs = {c: tok[i] for i, c in enumerate(cams)}
                    pred = vwm.query(obs, q[first], acts[first], states[last])
                out["goal"].append(tok[-1])
                out["pred"].append(pred.float())
                out["start"].append(obs[GOAL_CAMERA])
                out["dest"].append(world[last])
                out["ep"].append(base + ep)
                out["act"].append(acts[first])
                out["held"].append(ep >= n - max(1, round(val_fraction * n)))
        base += len(reader)
    if not out["dest"]:
        raise HwmError(f"no place or put-in segment in {[str(d) for d in datasets]}")
    return DestinationPairs(torch.stack(out["goal"]), torch.stack(out["pred"]), torch.stack(out["start"]),
                            torch.as_tensor(np.stack(out["dest"])), np.asarray(out["ep"]), np.asarray(out["held"]),
                            out["act"])


@torch.no_grad()
def destination_errors(model, pairs: DestinationPairs, rows: torch.Tensor, source: str) -> torch.Tensor:
    """The head's error (cm) on ``rows`` of the pairs, reading f_goal (``source="goal"``) or f_pred ("pred")."""
    goal = pairs.goal if source == "goal" else pairs.pred
    d = model.predict_destination({"goal_tokens": goal[rows], "goal_start_tokens": pairs.start[rows]})
    return (d * model.cfg.grounding_scale - pairs.destination[rows]).norm(dim=-1) * 100


def _summary(model, pairs: DestinationPairs, rows: torch.Tensor) -> dict[str, float]:
    tray = torch.as_tensor(["tray" in pairs.action[int(i)] for i in rows])
    out = {}
    for source in ("goal", "pred"):
        e = destination_errors(model, pairs, rows, source)
        out[f"f_{source}_mean_cm"] = round(float(e.mean()), 2)
        out[f"f_{source}_median_cm"] = round(float(e.median()), 2)
        if tray.any():
            out[f"f_{source}_tray_mean_cm"] = round(float(e[tray].mean()), 2)
    return out


def fit_destination(policy: str | Path, vwm: str | Path, encoder: str | Path, datasets: list[str | Path],
                    out: str | Path, steps: int = 2000, lr: float = 1e-3, batch_size: int = 64,
                    max_episodes: int | None = None, val_fraction: float = 0.2, seed: int = 0) -> dict:
    """Refit ``policy``'s destination head on pairs from ``datasets`` (half f_pred, half f_goal per batch) and
    write the policy with it to ``out``; returns (and writes to OUT/destination_fit.json) the held-out errors
    before and after, on the last ``val_fraction`` of each dataset's episodes."""
    from hwm.models.encoder import load_frozen_encoder
    from hwm.models.vla.policy_vla import load_policy_parts, save_policy
    from hwm.models.vwm.modeling_vwm import VisualWorldModel

    model, normalizer, meta = load_policy_parts(policy)
    if not model.cfg.goal_destination:
        raise HwmError(f"{policy} has no destination head: train it with --set goal_destination=true")
    enc = load_frozen_encoder(encoder)
    if enc.dim != model.cfg.goal_dim or enc.num_tokens != model.cfg.goal_tokens:
        raise HwmError(f"encoder {encoder} gives {enc.num_tokens} x {enc.dim} tokens, the policy reads "
                       f"{model.cfg.goal_tokens} x {model.cfg.goal_dim}")
    pairs = collect_pairs(datasets, enc, VisualWorldModel.load(vwm), max_episodes, val_fraction)
    val = torch.as_tensor(pairs.held_out)
    train_rows, val_rows = torch.nonzero(~val).squeeze(1), torch.nonzero(val).squeeze(1)
    if not len(train_rows) or not len(val_rows):
        raise HwmError(f"{len(pairs)} pairs from {len(set(pairs.episode))} episodes: too few to hold some out")
    before = _summary(model, pairs, val_rows)
    params = [*model.destination_head.parameters(), model.destination_pos]
    for p in model.parameters():
        p.requires_grad_(False)
    for p in params:
        p.requires_grad_(True)
    opt = torch.optim.Adam(params, lr=lr)
    gen = torch.Generator().manual_seed(seed)
    target = pairs.destination / model.cfg.grounding_scale
    half = batch_size // 2
    for _ in tqdm(range(steps), desc="destination head", dynamic_ncols=True):
        rows = train_rows[torch.randint(len(train_rows), (batch_size,), generator=gen)]
        goal = torch.cat([pairs.pred[rows[:half]], pairs.goal[rows[half:]]])
        d = model.predict_destination({"goal_tokens": goal, "goal_start_tokens": pairs.start[rows]})
        loss = F.smooth_l1_loss(d, target[rows], reduction="none").sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    after = _summary(model, pairs, val_rows)
    save_policy(out, model, normalizer, encoder_fingerprint=meta.get("encoder_fingerprint", ""))
    report = {"policy": str(policy), "vwm": str(vwm), "datasets": [str(d) for d in datasets],
              "pairs": len(pairs), "train_pairs": len(train_rows), "val_pairs": len(val_rows), "steps": steps,
              "lr": lr, "before": before, "after": after}
    (Path(out) / "destination_fit.json").write_text(json.dumps(report, indent=1))
    return report
