"""``hwm eval vla``: single subtasks in the simulator, from held-out (EVAL-seed) layouts.

For each primitive type (pick, take-out, place on each surface, put-in each container, open, close) a
short task containing it is reset to a held-out layout; the scripted expert executes the steps before
it; the simulator state is snapshotted; the expert executes the step once to get the true subgoal image
(f_goal = φ(agent view at its end)); the state is restored; then the policy runs the step with the
correct a_{m+1} (and f_goal for the H-WM variant), executing n of every k sampled actions.

Per rollout we record:

- ``success``: the step's effect (Add true, Del false) holds stably (5 consecutive control steps)
  within ``max_steps`` (oracle stop);
- ``head_success``: the effect holds at the moment the completion head first fires (p > 0.5 on
  ``COMPLETION_STEPS`` consecutive steps, as the runtime advances): what the runtime would see;
- per-step completion-head predictions against the effect labels (precision/recall/F1).
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hwm import seeds
from hwm.errors import HwmError
from hwm.fileio import atomic_write_json
from hwm.runtime.controller import COMPLETION_STEPS

# Primitive type -> (task, step index) cases; layouts rotate over the cases.
CASES: dict[str, list[tuple[str, int]]] = {
    "pick table": [("short/pick_tomato_sauce", 0), ("short/butter_in_basket", 0), ("short/pick_bowl", 0),
                   ("short/cream_cheese_on_tray", 0), ("short/pudding_in_drawer", 0)],
    "take-out basket_1": [("short/butter_out_of_basket", 0)],
    "place table": [("short/butter_out_of_basket", 1)],
    "place wooden_tray_1": [("short/butter_on_tray", 1), ("short/alphabet_soup_on_tray", 1),
                            ("short/left_bowl_on_tray", 1), ("short/salad_dressing_on_tray", 1)],
    "place cabinet_top_1": [("short/pudding_on_cabinet", 1), ("short/bowl_on_cabinet", 1)],
    "put-in basket_1": [("short/butter_in_basket", 1), ("short/tomato_sauce_in_basket", 1),
                        ("short/cream_cheese_in_basket", 1), ("short/alphabet_soup_in_basket", 1)],
    "put-in drawer_1": [("short/front_butter_in_drawer", 1), ("short/pudding_in_drawer", 1),
                        ("short/back_butter_in_drawer", 1)],
    "open-drawer drawer_1": [("short/open_drawer", 0), ("short/open_drawer_put_butter", 0)],
    "close-drawer drawer_1": [("short/close_drawer", 0), ("short/pudding_in_drawer_close", 2)],
}
SEED_OFFSET = 70_000  # EVAL seeds used here: EVAL.start + SEED_OFFSET + layout index
STABLE_STEPS = 5


@dataclass
class Job:
    primitive: str
    task: str
    step: int
    seed: int
    max_steps: int
    video: str | None = None
    goal_source: str = "true"  # "true": f_goal = phi(expert's end image); "vwm": f_pred from the visual world model


_POLICY = None
_ENCODER = None
_VWM = None


def _init_worker(model: str, encoder_path: str | None, threads: int = 1, vwm_path: str | None = None,
                 overrides: dict | None = None) -> None:
    import torch

    from hwm.models.vla.policy_vla import VlaPolicy

    torch.set_num_threads(threads)
    global _POLICY, _ENCODER
    _POLICY = VlaPolicy.load(model, overrides=overrides)
    if encoder_path:
        from hwm.models.encoder.modeling_encoder import load_frozen_encoder

        _ENCODER = load_frozen_encoder(encoder_path)
        _POLICY.attach_encoder(_ENCODER)
    if vwm_path:
        from hwm.models.vwm.modeling_vwm import VisualWorldModel

        global _VWM
        _VWM = VisualWorldModel.load(vwm_path)


def run_job(job: Job) -> dict:
    import gymnasium as gym

    import hwm.sim  # noqa: F401  (registers the env)
    from hwm.logic.codec import format_action
    from hwm.sim.expert import run_expert

    policy = _POLICY
    env = gym.make("hwm/Tabletop-v0", task=job.task, image_size=128, terminate_on_success=False,
                   max_steps=100_000)
    u = env.unwrapped
    plan = u.reference_plan
    action = plan[job.step]
    text = format_action(action)
    base = {"primitive": job.primitive, "task": job.task, "step": job.step, "seed": job.seed, "action": text}
    # One expert rollout through the step (a second rollout started mid-plan would re-read the grip from
    # the finger opening and drop a held object); snapshot the simulator when the step begins.
    snaps: dict = {}

    def on_subtask(out) -> None:
        if out.index == job.step - 1 and out.ok:
            snaps["pre"] = u.snapshot()

    if job.step == 0:
        env.reset(seed=job.seed)
        snaps["pre"] = u.snapshot()
        gt = run_expert(env, [action], reset=False)
    else:
        gt = run_expert(env, plan[: job.step + 1], seed=job.seed, on_subtask=on_subtask)
    if "pre" not in snaps:
        env.close()
        return {**base, "skipped": f"expert prefix failed: {gt.reason}"}
    if gt.failed_step is not None:
        env.close()
        return {**base, "skipped": f"expert failed the step: {gt.reason}"}
    snap = snaps["pre"]
    goal_image = gt.final_observation["observation.images.agentview"]
    expert_steps = gt.n_steps - snap["t"]
    u.restore(snap)
    obs = u.observation()
    goal = None
    if policy.cfg.uses_goal and job.goal_source == "vwm":
        goal = _predict_goal(u, obs, action)
    elif policy.cfg.uses_goal:
        goal = policy.goal_from_image(goal_image)
    # A worker reuses one policy across jobs: restart its sampling noise from the job's seed so a result
    # depends on the layout only, not on --workers or the jobs that worker ran before.
    policy.reset(seed=job.seed)
    policy.set_command(u.target)  # the restored snapshot's command (the expert's, settled)
    preds, labels, frames, texts = [], [], [], []
    success = head_success = None
    stable, fired_run, head_t, success_t = 0, 0, None, None
    t0 = time.perf_counter()
    t = 0
    for t in range(job.max_steps):
        out = policy.step(obs, text, goal, instruction=u.task.instruction)
        if job.video:
            frames.append([obs[k] for k in policy.cfg.cameras])
            texts.append(f"{text}  t={t}  p(done)={out.done_prob:.2f}")
        obs, _, _, _, info = env.step(out.action)
        effect = bool(action.effect_holds(info["logic.state"]))
        preds.append(out.done_prob > 0.5)
        labels.append(effect)
        fired_run = fired_run + 1 if out.done_prob > 0.5 else 0
        if head_success is None and fired_run >= COMPLETION_STEPS:  # as the runtime advances
            head_success, head_t = effect, t + 1
        stable = stable + 1 if effect else 0
        if success is None and stable >= STABLE_STEPS:
            success, success_t = True, t + 1
        if success is not None and head_success is not None:
            break
    seconds = time.perf_counter() - t0
    env.close()
    if job.video:
        from hwm.sim.video import save_video

        save_video(job.video, frames, texts)
    return {**base, "success": bool(success), "head_success": bool(head_success), "head_t": head_t,
            "success_t": success_t, "steps": t + 1, "expert_steps": expert_steps,
            "end_state": [round(float(v), 6) for v in obs["observation.state"]],
            "preds": [bool(p) for p in preds], "labels": labels, "seconds": seconds}


def _predict_goal(u, obs: dict, action):
    """f_pred^{m+1} = VWM(phi(obs_m) per camera, q_m, a_{m+1}, X_{m+1}), X_{m+1} from the true X_m."""
    import torch

    from hwm.logic.codec import format_action, format_state

    if _VWM is None:
        raise HwmError("goal_source 'vwm' needs a visual world model (--vwm)")
    with torch.no_grad():
        toks = {c: _ENCODER.encode(torch.from_numpy(obs[c]).permute(2, 0, 1)[None]).tokens[0]
                for c in _VWM.cfg.obs_cameras}
    nxt = action.apply(u.logical_state)
    return _VWM.query(toks, obs["observation.state"], format_action(action), format_state(nxt))


def make_jobs(layouts: int, max_steps: int, primitives: list[str] | None = None, goal_source: str = "true",
              split: str = "eval") -> list[Job]:
    jobs = []
    for prim, cases in CASES.items():
        if primitives and prim not in primitives:
            continue
        for j in range(layouts):
            task, step = cases[j % len(cases)]
            jobs.append(Job(prim, task, step, seeds.check_range(seeds.RANGES[split].start + SEED_OFFSET + j, split),
                            max_steps, goal_source=goal_source))
    return jobs


def summarize(results: list[dict]) -> dict:
    from hwm.training.vla import prf

    out: dict = {"per_primitive": {}, "skipped": [r for r in results if "skipped" in r]}
    done = [r for r in results if "skipped" not in r]
    for prim in CASES:
        rs = [r for r in done if r["primitive"] == prim]
        if not rs:
            continue
        out["per_primitive"][prim] = {
            "n": len(rs), "success": float(np.mean([r["success"] for r in rs])),
            "head_success": float(np.mean([r["head_success"] for r in rs])),
            "median_steps": float(np.median([r["success_t"] or r["steps"] for r in rs])),
            "median_expert_steps": float(np.median([r["expert_steps"] for r in rs])),
        }
    if done:
        p = np.concatenate([r["preds"] for r in done])
        lab = np.concatenate([r["labels"] for r in done])
        out["completion_rollouts"] = prf(p.astype(bool), lab.astype(bool))
        out["success_all"] = float(np.mean([r["success"] for r in done]))
        out["head_success_all"] = float(np.mean([r["head_success"] for r in done]))
    return out


def format_report(name: str, summary: dict) -> str:
    lines = [f"### {name}", "", "| primitive | n | success | success (head stop) | median steps (policy / expert) |",
             "|---|---|---|---|---|"]
    for prim, s in summary["per_primitive"].items():
        lines.append(f"| {prim} | {s['n']} | {s['success']:.0%} | {s['head_success']:.0%} | "
                     f"{s['median_steps']:.0f} / {s['median_expert_steps']:.0f} |")
    if "completion_rollouts" in summary:
        c = summary["completion_rollouts"]
        lines.append(f"\nall: success {summary['success_all']:.1%}, with head stop {summary['head_success_all']:.1%}; "
                     f"completion head per step in rollouts: precision {c['precision']:.3f}, recall {c['recall']:.3f}, "
                     f"F1 {c['f1']:.3f}")
    if summary["skipped"]:
        lines.append(f"skipped {len(summary['skipped'])} layouts (the expert failed before/at the step)")
    return "\n".join(lines)


def evaluate(model: str | Path, out: str | Path, layouts: int = 50, max_steps: int = 250, workers: int = 2,
             encoder_path: str | None = None, primitives: list[str] | None = None,
             video_dir: str | Path | None = None, vwm_path: str | None = None,
             overrides: dict | None = None, split: str = "eval") -> dict:
    """``overrides``: inference settings (``VlaInferenceConfig`` fields), e.g. {"n_action_steps": 2}.
    ``split``: the layout seeds, "eval" (reported figures) or "valid" (choosing settings)."""
    from hwm.models.vla.policy_vla import load_policy_parts, with_inference
    from hwm.parallel import parallel_map

    if split not in ("eval", "valid"):
        raise HwmError(f"split must be 'eval' or 'valid', got {split!r}")
    net = load_policy_parts(model)[0]
    with_inference(net.inference, overrides)  # fail fast, before starting workers
    encoder_path = encoder_path or net.derived.encoder_path
    if net.cfg.uses_goal and not encoder_path:
        raise HwmError("the hwm policy needs the frozen encoder for f_goal: pass --encoder")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = make_jobs(layouts, max_steps, primitives, "vwm" if vwm_path else "true", split)
    if video_dir:
        seen = set()
        for j in jobs:
            if j.primitive not in seen:
                seen.add(j.primitive)
                j.video = str(Path(video_dir) / f"{j.primitive.replace(' ', '_')}_seed{j.seed}.mp4")
    # One thread: batch-1 inference is dispatch-bound, and a second thread stalls when the other core is busy.
    init = functools.partial(_init_worker, str(model), encoder_path, 1, vwm_path, overrides)
    results = list(parallel_map(run_job, jobs, workers=workers, desc="vla eval", initializer=init))
    summary = summarize(results)
    name = "vla_eval_fpred.json" if vwm_path else "vla_eval.json"
    atomic_write_json(out / name, {"summary": summary, "results": results}, indent=None)
    return summary
