"""Does an H-WM policy put a held object where its subgoal shows it? (session 25; docs/vla.md)

    python scripts/goal_follow_probe.py POLICY [TASK] [LAYOUTS]     # e.g. checkpoints/tiny/vla-hwm loho/t4 6

On VALID layouts of a task with three places into one region (the tray: loho/t3, loho/t4; the basket: loho/t2) the
scripted expert runs the plan up to the 2nd or 3rd place / put-in (plan steps 3 and 5) and the simulator is
snapshotted. From that snapshot, with the same noise seed, the policy runs the
place with goal A = phi of the expert's own end image, B = phi of the end image of an expert that chose another
clear spot >= 6 cm away (place_spot="random"), and V = the visual world model's f_pred. Prints one JSON line per run
(where the object is when the completion head fires) and a summary: a policy that reads the subgoal ends nearer
the spot of the goal it was given.
"""

from __future__ import annotations

import json
import sys

import gymnasium as gym
import numpy as np

import hwm.sim  # noqa: F401  (registers the env)
from hwm import seeds
from hwm.evaluation.vla import predict_goal, restore, snapshot
from hwm.logic.codec import format_action
from hwm.models.encoder.modeling_encoder import load_frozen_encoder
from hwm.models.vla.policy_vla import VlaPolicy
from hwm.models.vwm.modeling_vwm import VisualWorldModel
from hwm.sim.expert import Imperfections, run_expert

CAMERA = "observation.images.agentview"


def main(model: str, task: str = "loho/t4", layouts: int = 6, checkpoints: str = "checkpoints/tiny") -> None:
    policy = VlaPolicy.load(model)
    enc = load_frozen_encoder(f"{checkpoints}/encoder")
    policy.attach_encoder(enc)
    vwm = VisualWorldModel.load(f"{checkpoints}/vwm")
    rows = []
    for i in range(layouts):
        seed = seeds.RANGES["valid"].start + 50_000 + i
        env = gym.make("hwm/Tabletop-v0", task=task, image_size=128, terminate_on_success=False, max_steps=100_000)
        u = env.unwrapped
        plan = u.reference_plan
        for k in (3, 5):
            action, obj, snaps = plan[k], plan[k].args[0], {}

            def on_subtask(out, k=k, snaps=snaps, u=u):
                if out.index == k - 1 and out.ok:
                    snaps["pre"] = snapshot(u)

            gt = run_expert(env, plan[: k + 1], seed=seed, on_subtask=on_subtask)
            if "pre" not in snaps or gt.failed_step is not None:
                continue
            spots = {"A": u.entity_position(obj)[:2].copy()}
            goals = {"A": policy.goal_from_image(gt.final_observation[CAMERA])}
            for s in range(12):
                restore(u, snaps["pre"])
                r = run_expert(env, [action], reset=False, seed=seed,
                               imperfections=Imperfections(place_spot="random", seed=s))
                xy = u.entity_position(obj)[:2].copy()
                if r.failed_step is None and np.linalg.norm(xy - spots["A"]) >= 0.06:
                    spots["B"], goals["B"] = xy, policy.goal_from_image(r.final_observation[CAMERA])
                    break
            if "B" not in goals:
                continue
            restore(u, snaps["pre"])
            goals["V"] = predict_goal(vwm, enc, u, u.observation(), action)
            for name, goal in goals.items():
                restore(u, snaps["pre"])
                obs = u.observation()
                policy.reset(seed=seed)
                policy.set_command(u.target)
                fired, steps, info = 0, 0, {}
                while steps < 250 and fired < 2:
                    steps += 1
                    out = policy.step(obs, format_action(action), goal)
                    obs, _, _, _, info = env.step(out.action)
                    fired = fired + 1 if out.done_prob > 0.5 else 0
                end = u.entity_position(obj)[:2].copy()
                row = {"seed": seed, "step": k, "goal": name, "end": end.round(3).tolist(),
                       "to_A_cm": float(np.linalg.norm(end - spots["A"]) * 100),
                       "to_B_cm": float(np.linalg.norm(end - spots["B"]) * 100),
                       "ok": bool(action.effect_holds(info["logic.state"])), "steps": steps}
                rows.append(row)
                print(json.dumps(row), flush=True)
        env.close()
    by = {g: {(r["seed"], r["step"]): r for r in rows if r["goal"] == g} for g in "ABV"}
    follow = [by["A"][c]["to_B_cm"] - by["B"][c]["to_B_cm"] for c in by["A"]]
    follow += [by["B"][c]["to_A_cm"] - by["A"][c]["to_A_cm"] for c in by["A"]]
    held = " / ".join(f"{sum(r['ok'] for r in by[g].values())}" for g in "ABV")
    print(f"{len(by['A'])} places: effect holds (A / B / V) {held}; "
          f"nearer the given goal's spot by {np.mean(follow):.1f} cm on average")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else "loho/t4", int(sys.argv[3]) if len(sys.argv) > 3 else 6)
