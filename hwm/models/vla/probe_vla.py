"""Grounding probe: does the policy see where its target is from states the demonstrations never visit?

Validation metrics score the grounding head on demonstration frames, where the gripper is on the expert's
path (session 11: 0.4 cm). A policy that drifts a few centimetres off that path is judged by how it reads
*other* states. This probe teleports the gripper to random offsets (random direction, two heights) from
the grasp point of a pick in held-out layouts, renders, and compares the head's offset estimate with the
truth; and, on the same layouts, along the expert's own pick (on the path). Per band of true offset it
reports the *gain* (least-squares slope of estimate on truth: 1 = sees the offset, 0 = believes it is
there) and the mean error; keypoint 0 of each camera against the target's true image position says
whether the image tokenizer found the object at all.

*Near the grasp* (session 16): the last centimetres, where a grasp is won or lost. The gripper is teleported
0-3 cm beside the grasp point at a few heights just above the expert's grasp height, in held-out pick and
take-out layouts; per (primitive, height) the gain. Demonstrations come down centred, so a head that
learned "low means there" reads gain 0 here however well it does higher up.
"""

from __future__ import annotations

import numpy as np
import torch

from hwm import seeds
from hwm.errors import HwmError

BANDS_CM: tuple[tuple[float, float], ...] = ((0, 2), (2, 5), (5, 8), (8, 14))
HEIGHTS = (0.15, 0.25)  # TCP heights (m) of the teleported gripper: above every object, below the home pose
SEED_OFFSET = 80_000  # EVAL seeds used here: EVAL.start + SEED_OFFSET + layout index
HOLD_STEPS = 3  # control steps after a teleport, so the fingers settle at the commanded opening
NEAR_HEIGHTS = (0.01, 0.03, 0.06)  # m above the expert's grasp height (TCP) for the near-grasp probe
NEAR_MAX_OFFSET = 0.03
NEAR_PRIMITIVES = ("pick table", "take-out basket_1")


def _bands(rows: list[tuple[np.ndarray, np.ndarray]]) -> list[dict]:
    out = []
    for lo, hi in BANDS_CM:
        sel = [(t, e) for t, e in rows if lo <= np.linalg.norm(t) * 100 < hi]
        if sel:
            out.append({"band_cm": [lo, hi], **_gain(sel)})  # chance: always answering "here"
    return out


def _gain(rows: list[tuple[np.ndarray, np.ndarray]]) -> dict:
    t = np.array([r[0] for r in rows])
    e = np.array([r[1] for r in rows])
    return {"n": len(rows), "gain": float((e * t).sum() / max(float((t * t).sum()), 1e-12)),
            "error_cm": float(np.linalg.norm(e - t, axis=1).mean() * 100),
            "chance_cm": float(np.linalg.norm(t, axis=1).mean() * 100)}


def probe_grounding(policy, layouts: int = 20, samples: int = 6, max_offset: float = 0.14,
                    seed: int = 0, near_samples: int = 4) -> dict:
    """Off-path and on-path grounding of a loaded :class:`VlaPolicy` on ``layouts`` held-out pick layouts."""
    import gymnasium as gym

    import hwm.sim  # noqa: F401  (registers the env)
    from hwm.evaluation.vla import CASES, restore, snapshot
    from hwm.logic.codec import format_action
    from hwm.sim.env import camera_projector, command_leads
    from hwm.sim.expert import Expert, grip_command, run_expert

    net = policy.model
    if net.grounding_head is None:
        raise HwmError("this policy has no grounding head (trained with grounding_weight=0): nothing to probe")
    if layouts < 1 or samples < 1 or not 0 < max_offset <= 0.3:
        raise HwmError(f"need layouts >= 1, samples >= 1 and 0 < max_offset <= 0.3 m; got {layouts}, {samples}, "
                       f"{max_offset}")
    cams = list(net.cfg.cameras)
    conv = net.cfg.image_tokenizer == "conv"
    rng = np.random.default_rng(seed)
    off_path: list[tuple[np.ndarray, np.ndarray]] = []
    on_path: list[tuple[np.ndarray, np.ndarray]] = []
    kp_err: dict[str, list[float]] = {c: [] for c in cams}

    def read(obs: dict, text: str, command: np.ndarray) -> np.ndarray:
        policy.set_command(command)  # the env's command for this observation (command_input policies)
        with torch.no_grad():
            return net.locate_target(policy._batch(obs, text, None))[0, :2].numpy()

    def layout(task: str, k: int):
        """Held-out layout k of ``task``, freshly reset."""
        env = gym.make("hwm/Tabletop-v0", task=task, image_size=128, terminate_on_success=False)
        env.reset(seed=seeds.check_range(seeds.EVAL.start + SEED_OFFSET + k, "eval"))
        return env, env.unwrapped

    def teleport(env, xyz: tuple[float, float, float], yaw: float, opening: float) -> dict:
        """Put the gripper there and let the fingers settle at ``opening``; the observation after."""
        env.unwrapped.set_gripper(*xyz, yaw, opening)
        hold = np.array([0, 0, 0, 0, grip_command(opening)], dtype=np.float32)
        for _ in range(HOLD_STEPS):
            obs, *_ = env.step(hold)
        return obs

    cases = CASES["pick table"]
    projectors_by_task: dict[str, list] = {}
    for k in range(layouts):
        task = cases[k % len(cases)][0]
        env, u = layout(task, k)
        action = u.reference_plan[0]
        obj, text = action.args[0], policy.text_for(format_action(action))
        policy.reset(seed=k)
        # On the path: every frame of the expert's own pick, gripper above 10 cm (before the grasp), with
        # the command replayed from its actions (the callback runs a step late, after env.target moved on).
        recs: list = []
        run_expert(env, [action], reset=False, on_step=recs.append)
        qs = np.array([r.observation["observation.state"] for r in recs], dtype=np.float64)
        commands = qs[:, :4] + command_leads(qs, np.array([r.action for r in recs]))
        for rec, q, cmd in zip(recs, qs, commands, strict=True):
            if q[2] > 0.10:
                on_path.append((np.asarray(rec.target_position)[:2] - q[:2], read(rec.observation, text, cmd)))
        env.reset(seed=seeds.check_range(seeds.EVAL.start + SEED_OFFSET + k, "eval"))  # the same layout, untouched
        gx, gy, gyaw, opening, _ = Expert(u).plan_grasp(u.scene.objects[obj])
        if conv and task not in projectors_by_task:  # camera_projector builds a scene: once per task
            projectors_by_task[task] = [camera_projector(task, c) for c in cams]
        projectors = projectors_by_task.get(task, [])
        for _ in range(samples):
            r, a = rng.uniform(0, max_offset), rng.uniform(0, 2 * np.pi)
            obs = teleport(env, (gx + r * np.cos(a), gy + r * np.sin(a), float(rng.choice(HEIGHTS))), gyaw, opening)
            q = obs["observation.state"]
            world = u.entity_position(obj)
            off_path.append((world[:2] - q[:2], read(obs, text, u.target)))
            for c, tok, proj in zip(cams, net.image_tok if conv else [], projectors, strict=False):
                if proj is None:
                    continue
                px = proj(world[None].astype(np.float32), q[None].astype(np.float32))[0]
                if np.all(np.abs(px) < 1):  # the object is in this camera's view
                    kp = tok.last_keypoints[0, 0].numpy()  # from the read() just above
                    kp_err[c].append(float(np.linalg.norm(kp - px) * net.cfg.image_size / 2))
        env.close()
    near = {}
    geometry = None
    if conv and len(cams) == 2:
        from hwm.models.vla.geometry_vla import target_features
        from hwm.sim.env import camera_geometry

        geometry = net.cfg.camera_geometry or camera_geometry(CASES[NEAR_PRIMITIVES[0]][0][0], cams)
    for prim in NEAR_PRIMITIVES if near_samples > 0 else ():
        rows: dict[float, list] = {h: [] for h in NEAR_HEIGHTS}
        for k in range(layouts):
            task, step = CASES[prim][k % len(CASES[prim])]
            env, u = layout(task, k)
            action = u.reference_plan[step]
            if step:  # bring the layout to this step (e.g. the object put in the basket first)
                run_expert(env, list(u.reference_plan[:step]), reset=False)
            obj, text = action.args[0], policy.text_for(format_action(action))
            expert = Expert(u)
            gx, gy, gyaw, opening, _ = expert.plan_grasp(u.scene.objects[obj])
            gz = expert.grasp_height(u.scene.objects[obj])
            snap = snapshot(u)
            for h in NEAR_HEIGHTS:
                for _ in range(near_samples):
                    r, a = rng.uniform(0, NEAR_MAX_OFFSET), rng.uniform(0, 2 * np.pi)
                    restore(u, snap)
                    obs = teleport(env, (gx + r * np.cos(a), gy + r * np.sin(a), gz + h), gyaw, opening)
                    q = obs["observation.state"]
                    true, est = u.entity_position(obj)[:2] - q[:2], read(obs, text, u.target)
                    tri = None
                    if geometry is not None:  # what keypoint 0 of the two cameras says, through their rays
                        kps = net.target_keypoints()
                        pose = torch.as_tensor(np.asarray(q[:4], dtype=np.float32))[None]
                        tri = target_features(geometry, cams, kps, pose, 1.0)[0, :2].numpy()
                    rows[h].append((true, est, tri))
            env.close()
        near[prim] = [{"height_cm": round(h * 100, 1), **_gain([(t, e) for t, e, _ in rs]),
                       **({"triangulated": _gain([(t, g) for t, _, g in rs])} if geometry is not None else {})}
                      for h, rs in rows.items()]
    return {"layouts": layouts, "samples_per_layout": samples, "max_offset_m": max_offset, "heights_m": HEIGHTS,
            "off_path": _bands(off_path), "on_path": _bands(on_path),
            "keypoint_median_px": {c: float(np.median(v)) if v else None for c, v in kp_err.items()},
            "near_grasp": near}


def format_probe(name: str, probe: dict) -> str:
    lines = [f"grounding probe of {name}: pick targets in {probe['layouts']} held-out layouts; off the path = "
             f"gripper teleported up to {probe['max_offset_m'] * 100:.0f} cm from the grasp point at heights "
             f"{', '.join(f'{h:.2f}' for h in probe['heights_m'])} m ({probe['samples_per_layout']} per layout); "
             "on the path = the expert's own pick. Gain 1 = the head sees the offset, 0 = it believes the "
             "gripper is there; chance = always answering 0.", "",
             "| where | true offset (cm) | n | gain | error (cm) | chance (cm) |", "|---|---|---|---|---|---|"]
    for where in ("on_path", "off_path"):
        for b in probe[where]:
            lo, hi = b["band_cm"]
            lines.append(f"| {where.replace('_', ' ')} | {lo:g}-{hi:g} | {b['n']} | {b['gain']:.2f} | "
                         f"{b['error_cm']:.1f} | {b['chance_cm']:.1f} |")
    if probe.get("near_grasp"):
        lines += ["", f"near the grasp: gripper teleported 0-{NEAR_MAX_OFFSET * 100:.0f} cm beside the grasp point, "
                  "this far above the expert's grasp height; triangulated = keypoint 0 of the two cameras through "
                  "their pinhole models (what the image tokenizer knows)", "",
                  "| primitive | height (cm) | n | gain | error (cm) | chance (cm) | triangulated: gain | error (cm) |",
                  "|---|---|---|---|---|---|---|---|"]
        for prim, rows in probe["near_grasp"].items():
            for r in rows:
                tri = r.get("triangulated")
                lines.append(f"| {prim} | +{r['height_cm']:.0f} | {r['n']} | {r['gain']:.2f} | {r['error_cm']:.1f} | "
                             f"{r['chance_cm']:.1f} | " + (f"{tri['gain']:.2f} | {tri['error_cm']:.1f} |" if tri
                                                          else "- | - |"))
    kp = {c.removeprefix("observation.images."): v for c, v in probe["keypoint_median_px"].items() if v is not None}
    if kp:
        lines += ["", "keypoint 0 off the path, median error in pixels of the policy's image: "
                  + ", ".join(f"{c} {v:.2f}" for c, v in kp.items())]
    return "\n".join(lines)
