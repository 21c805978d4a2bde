"""``hwm eval vwm``: latent subgoals on held-out episodes against two baselines, the pixel-level variant,
the state estimator at subtask boundaries, one-query latency, and a PNG.

For every subtask m of every held-out episode, at its first frame (the query time): f_pred from the model,
f_goal = φ(the subtask's goal keyframe). All comparisons are in standardized φ space (the model's feature
statistics): cosine similarity of the flattened token sets, sliced Wasserstein distance (256 fixed
projections) between the token sets, and retrieval top-1: is f_pred nearest (cosine) to its own goal
among the goal keyframes of all subtasks of the same episode? Baselines: "goal = current features"
(φ(obs_m)) and "goal = mean goal feature of that action type" (the action schema, e.g. ``pick``, averaged
over the training subtasks).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from hwm import seeds
from hwm.fileio import atomic_path, atomic_write_json, atomic_write_text
from hwm.models.common.swd import random_projections, sliced_wasserstein
from hwm.models.vwm.data_vwm import SubtaskData
from hwm.models.vwm.metrics_vwm import retrieval_hits
from hwm.models.vwm.modeling_vwm import VisualWorldModel


def action_type(action: str) -> str:
    return action.strip("()").split(" ")[0]


def _metrics(model: VisualWorldModel, data: SubtaskData, preds: torch.Tensor, goals: torch.Tensor) -> dict:
    zp, zg = model.standardize(preds), model.standardize(goals)
    cos = F.cosine_similarity(zp.flatten(1), zg.flatten(1)).numpy()
    theta = random_projections(zp.shape[-1], 256, torch.Generator().manual_seed(0))
    swd = sliced_wasserstein(zp, zg, theta).numpy()
    hits = retrieval_hits(zp, zg, [s.episode for s in data.items])
    per_task: dict[str, list[bool]] = {}
    for s, hit in zip(data.items, hits, strict=True):
        per_task.setdefault(s.task, []).append(hit)
    return {"cos": float(cos.mean()), "swd": float(swd.mean()), "retrieval_top1": float(np.mean(hits)),
            "retrieval_per_task": {k: float(np.mean(v)) for k, v in sorted(per_task.items())},
            "hits": [bool(h) for h in hits]}


@torch.no_grad()
def evaluate_vwm(model_path: str | Path, dataset: str | Path, train_dataset: str | Path, out: str | Path,
                 cache: str | Path | None = None, train_cache: str | Path | None = None,
                 pixel_model: str | Path | None = None, encoder_path: str | Path | None = None,
                 state_model: str | Path | None = None, png_rows: int = 6, spread_samples: int = 0) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_grad_enabled(False)
    model = VisualWorldModel.load(model_path)
    cfg = model.cfg
    data = SubtaskData(dataset, cache, cfg.obs_cameras, cfg.goal_camera)
    ep_seeds = [data.reader.episodes[e]["hwm"].get("seed") for e in range(len(data.reader))]
    held_out = all(s is not None and s in seeds.EVAL for s in ep_seeds)
    items = data.items
    goals = torch.stack([data.goal(s) for s in items])
    obs = torch.stack([data.obs(s.episode, s.first) for s in items])
    q = torch.as_tensor(np.stack([data.q(s.episode)[s.first] for s in items]))
    text = [(s.action, s.state) for s in items]
    preds = []
    for i in range(0, len(items), 64):
        ids = model.encode_text([a for a, _ in text[i:i + 64]], [x for _, x in text[i:i + 64]])
        preds.append(model.predict(obs[i:i + 64], q[i:i + 64], ids, generator=torch.Generator().manual_seed(i)))
    f_pred = torch.cat(preds)
    current = obs[:, cfg.obs_cameras.index(cfg.goal_camera)]
    train = SubtaskData(train_dataset, train_cache, cfg.obs_cameras, cfg.goal_camera)
    sums: dict[str, torch.Tensor] = {}
    counts: dict[str, int] = {}
    for s in train.items:
        k = action_type(s.action)
        sums[k] = sums.get(k, 0) + train.goal(s)
        counts[k] = counts.get(k, 0) + 1
    overall = sum(sums.values()) / sum(counts.values())
    mean_goal = torch.stack([sums[k] / counts[k] if (k := action_type(s.action)) in sums else overall
                             for s in items])
    results: dict = {"dataset": str(dataset), "episodes": len(data.reader), "subtasks": len(items),
                     "held_out_eval_seeds": held_out, "flow_steps": model.inference.flow_steps, "rows": {}}
    results["rows"]["vwm (latent)"] = _metrics(model, data, f_pred, goals)
    results["rows"]["baseline: goal = current features"] = _metrics(model, data, current, goals)
    results["rows"]["baseline: mean goal of the action type"] = _metrics(model, data, mean_goal, goals)
    if spread_samples:
        seen = {s.state for s in train.items}
        hits = np.array(results["rows"]["vwm (latent)"]["hits"])
        results["confidence"] = _confidence(model, data, obs, q, text, f_pred, goals, hits, spread_samples, seen)
    pix_imgs = None
    if pixel_model is not None:
        from hwm.models.encoder import load_frozen_encoder
        from hwm.models.vwm.pixel_vwm import PixelSubgoalGenerator, resize

        gen = PixelSubgoalGenerator.load(pixel_model)
        enc = load_frozen_encoder(encoder_path or data.cache.meta["encoder_path"])
        feats, pix_imgs = [], []
        for i in range(0, len(items), 32):
            chunk = items[i:i + 32]
            img = torch.stack([_frame(data, s.episode, s.first, cfg.goal_camera) for s in chunk]).float() / 255
            img = resize(img, gen.cfg.image_size)
            g = gen(img, q[i:i + 32], gen.encode_text([s.action for s in chunk], [s.state for s in chunk]))
            pix_imgs.append(g)
            feats.append(enc.encode(g).tokens)
        pix_imgs = torch.cat(pix_imgs)
        results["rows"]["pixel-level variant"] = _metrics(model, data, torch.cat(feats), goals)
    # latency of one query (prefix once + flow_steps Euler steps), median of 20
    one = {c: obs[0, j] for j, c in enumerate(cfg.obs_cameras)}
    times = []
    for k in range(22):
        t0 = time.perf_counter()
        model.query(one, q[0], items[0].action, items[0].state, seed=k)
        times.append(time.perf_counter() - t0)
    results["query_latency_ms"] = 1000 * float(np.median(times[2:]))
    results["torch_threads"] = torch.get_num_threads()
    if state_model is not None:
        from hwm.models.state.modeling_state import StateClassifier
        from hwm.training.state import evaluate_frames, load_frames

        clf = StateClassifier.load(state_model)
        frames = load_frames(dataset, cache, clf.cfg, clf, 1, boundaries_only=True)
        results["state_estimator"] = evaluate_frames(clf, frames)
    results["png"] = str(_png(data, items, results["rows"]["vwm (latent)"], f_pred, goals, model, pix_imgs,
                              out / "vwm_subgoals.png", png_rows))
    atomic_write_json(out / "vwm_eval.json", results)
    atomic_write_text(out / "vwm_eval.md", format_report(results) + "\n")
    return results


def auroc(scores: np.ndarray, positive: np.ndarray) -> float | None:
    """P(score of a random positive > score of a random negative), ties counting half; None without both."""
    pos, neg = scores[positive], scores[~positive]
    if not len(pos) or not len(neg):
        return None
    greater = (pos[:, None] > neg[None, :]).mean()
    ties = (pos[:, None] == neg[None, :]).mean()
    return float(greater + 0.5 * ties)


def _confidence(model: VisualWorldModel, data: SubtaskData, obs: torch.Tensor, q: torch.Tensor,
                text: list[tuple[str, str]], f_pred: torch.Tensor, goals: torch.Tensor, hits: np.ndarray, k: int,
                seen: set[str]) -> dict:
    """Candidate subgoal confidences, judged by whether they flag the subtasks whose subgoal retrieval misses.

    Spread: k more flow samples per subtask (other noise), 1 - their mean pairwise cosine in standardized φ space;
    a runtime could compute it for k extra queries. Novelty: the subtask's X_{m+1} never occurs in the training
    data (a lookup a runtime could do too). A useful confidence flags the misses (AUROC well above 0.5)."""
    batches = [(i, model.encode_text([a for a, _ in text[i:i + 64]], [x for _, x in text[i:i + 64]]))
               for i in range(0, len(text), 64)]
    samples = []
    for j in range(k):
        chunk = [model.predict(obs[i:i + 64], q[i:i + 64], ids,
                               generator=torch.Generator().manual_seed(10_000 * (j + 1) + i)) for i, ids in batches]
        samples.append(model.standardize(torch.cat(chunk)).flatten(1))
    pairs = [F.cosine_similarity(samples[a], samples[b]) for a in range(k) for b in range(a + 1, k)]
    spread = (1 - torch.stack(pairs).mean(0)).numpy() if pairs else np.zeros(len(text))
    zp, zg = model.standardize(f_pred), model.standardize(goals)
    cos = F.cosine_similarity(zp.flatten(1), zg.flatten(1)).numpy()
    novel = np.array([s.state not in seen for s in data.items])
    split = {}
    for name, mask in (("state in the training data", ~novel), ("state not in the training data", novel)):
        if mask.any():
            split[name] = {"subtasks": int(mask.sum()), "retrieval_top1": float(hits[mask].mean()),
                           "cos": float(cos[mask].mean()), "spread": float(spread[mask].mean())}
    return {"samples": k, "spread_mean": float(spread.mean()),
            "spread_hits": float(spread[hits].mean()) if hits.any() else None,
            "spread_misses": float(spread[~hits].mean()) if (~hits).any() else None,
            "auroc_spread_for_misses": auroc(spread, ~hits),
            "auroc_novelty_for_misses": auroc(novel.astype(float), ~hits),
            "corr_spread_cos": float(np.corrcoef(spread, cos)[0, 1]) if len(cos) > 1 and spread.std() > 0 else None,
            "by_state": split}


def _frame(data: SubtaskData, ep: int, t: int, camera: str) -> torch.Tensor:
    key = (ep, camera)
    cache = data.__dict__.setdefault("_video_cache", {})
    if key not in cache:
        if len(cache) > 8:
            cache.pop(next(iter(cache)))
        cache[key] = torch.from_numpy(data.reader.video(ep, camera)).permute(0, 3, 1, 2)
    return cache[key][t]


def _png(data, items, row, f_pred, goals, model, pix_imgs, path: Path, n_rows: int) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cam = model.cfg.goal_camera
    # half the rows where retrieval was right, half where it was wrong (spread over the episodes)
    hits = np.flatnonzero(row["hits"])
    miss = np.flatnonzero(~np.asarray(row["hits"]))
    n_miss = min(len(miss), n_rows // 2)
    n_hit = min(len(hits), n_rows - n_miss)
    pick = sorted([*hits[np.linspace(0, len(hits) - 1, n_hit).round().astype(int)][:n_hit],
                   *miss[np.linspace(0, len(miss) - 1, n_miss).round().astype(int)][:n_miss]])
    n_rows = len(pick)
    by_ep: dict[int, list[int]] = {}
    for i, s in enumerate(items):
        by_ep.setdefault(s.episode, []).append(i)
    cols = 4 if pix_imgs is not None else 3
    fig, axes = plt.subplots(n_rows, cols, figsize=(2.6 * cols, 2.7 * n_rows), squeeze=False)
    zp, zg = model.standardize(f_pred), model.standardize(goals)
    for r, i in enumerate(pick):
        s = items[i]
        cand = by_ep[s.episode]
        sims = F.cosine_similarity(zp[i].flatten()[None], zg[cand].flatten(1))
        j = cand[int(sims.argmax())]
        panels = [(_frame(data, s.episode, s.first, cam), f"obs_m: {s.action}"),
                  (_frame(data, s.episode, s.goal, cam), "true subgoal"),
                  (_frame(data, items[j].episode, items[j].goal, cam),
                   "nearest keyframe to f_pred " + ("(correct)" if j == i else "(WRONG)"))]
        if pix_imgs is not None:
            panels.append(((pix_imgs[i] * 255).byte(), "pixel variant's image"))
        for c, (img, title) in enumerate(panels):
            axes[r, c].imshow(img.permute(1, 2, 0).numpy())
            axes[r, c].set_title(title, fontsize=7)
            axes[r, c].axis("off")
    fig.suptitle(f"held-out subtasks ({data.reader.root.name}); retrieval top-1 {row['retrieval_top1']:.1%}",
                 fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
    return path


def format_report(r: dict) -> str:
    lines = [f"{r['subtasks']} subtasks of {r['episodes']} episodes in {r['dataset']} "
             f"(all seeds in the EVAL range: {r['held_out_eval_seeds']}); {r['flow_steps']} flow steps", "",
             "| goal | retrieval top-1 | cos(f, f_goal) | SWD(f, f_goal) |", "|---|---|---|---|"]
    for name, m in r["rows"].items():
        lines.append(f"| {name} | {m['retrieval_top1']:.1%} | {m['cos']:.3f} | {m['swd']:.3f} |")
    lat = r["rows"]["vwm (latent)"]["retrieval_per_task"]
    lines += ["", "Latent retrieval per task: " + ", ".join(f"{k} {v:.0%}" for k, v in lat.items()),
              f"One VWM query: {r['query_latency_ms']:.1f} ms ({r['torch_threads']} threads)"]
    if "confidence" in r:
        c = r["confidence"]

        def num(x: float | None, fmt: str = ".3f") -> str:
            return "n/a" if x is None else format(x, fmt)

        lines += ["", f"Subgoal confidence ({c['samples']} flow samples per subtask): spread "
                  f"{num(c['spread_hits'], '.4f')} on retrieval hits, {num(c['spread_misses'], '.4f')} on misses; "
                  f"AUROC for the misses: spread {num(c['auroc_spread_for_misses'])}, novel symbolic state "
                  f"{num(c['auroc_novelty_for_misses'])} (0.5 = no better than chance); corr(spread, cos) "
                  f"{num(c['corr_spread_cos'], '.2f')}", "",
                  "| subtasks | n | retrieval top-1 | cos(f, f_goal) | spread |", "|---|---|---|---|---|"]
        lines += [f"| {name} | {m['subtasks']} | {m['retrieval_top1']:.1%} | {m['cos']:.3f} | {m['spread']:.4f} |"
                  for name, m in c["by_state"].items()]
    if "state_estimator" in r:
        s = r["state_estimator"]
        lines += ["", f"State estimator on {s['frames']} frames at subtask boundaries: exact-state accuracy "
                  f"{s['exact_structured']:.1%} (structured decoding; plain 0.5 threshold {s['exact_threshold']:.1%}),"
                  f" macro per-atom F1 {s['macro_f1']:.3f}", "", "| atom | F1 | support |", "|---|---|---|"]
        lines += [f"| `{a}` | {f:.3f} | {s['support'][a]} |" for a, f in s["per_atom_f1"].items()]
    return "\n".join(lines)
