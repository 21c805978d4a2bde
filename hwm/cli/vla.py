"""``hwm train vla`` and ``hwm eval vla``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hwm.cli.args import add_training_arguments, parse_overrides, set_threads


def register_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "vla", help="train the guided VLA policy (a variant)",
        description="Flow-matching training of the guided VLA with its completion head on a synchronized dataset. "
        "Variants: unguided (full instruction, whole episodes), language (subtask sentence), logic (a_{m+1}), "
        "hwm (a_{m+1} + phi goal tokens). Resumes from the newest checkpoint in --out; the usable policy is "
        "written to OUT/model at every checkpoint.",
    )
    p.add_argument("--variant", choices=("unguided", "language", "logic", "hwm"), required=True)
    p.add_argument("--data", type=Path, nargs="+", default=[Path("runs/data/short800")],
                   help="one or more datasets (e.g. demonstrations + `hwm data recover` output); the first one's "
                   "statistics normalize all of them")
    p.add_argument("--data-weights", type=float, nargs="+", default=None, metavar="W",
                   help="sampling weight of each --data dataset, in order (default 1 each): 3 draws a dataset's "
                   "frames as often as listing it three times, loading it once")
    p.add_argument("--val-data", type=Path, default=None, help="held-out dataset for validation metrics")
    p.add_argument("--out", type=Path, default=None, help="run folder (default runs/vla/VARIANT)")
    p.add_argument("--encoder", default=None, help="frozen phi folder (hwm variant), e.g. runs/encoder/tiny")
    p.add_argument("--max-episodes", type=int, default=None)
    add_training_arguments(p, checkpoint_every=500)
    p.set_defaults(func=cmd_train)
    d = sub.add_parser(
        "vla-destination", help="refit an H-WM policy's destination head on the visual world model's subgoals",
        description="The destination head (--set goal_destination=true) learns from the true f_goal; at run time it "
        "reads the VWM's f_pred. This collects every place / put-in of the datasets (f_goal, f_pred from the VWM's "
        "run-time query, the first frame, where the object ended), refits the head alone on both kinds of subgoal, "
        "and writes the policy with it to --out, with OUT/destination_fit.json (held-out errors before and after).",
        epilog="example: hwm train vla-destination --policy runs/vla/hwm_r27/model --vwm checkpoints/tiny/vwm "
        "--encoder checkpoints/tiny/encoder --data runs/data/order_aim_loho300t --out runs/vla/hwm_r27d/model",
    )
    d.add_argument("--policy", type=Path, required=True, help="an H-WM policy folder with a destination head")
    d.add_argument("--vwm", type=Path, default=Path("checkpoints/tiny/vwm"), help="visual world model folder")
    d.add_argument("--encoder", type=Path, default=Path("checkpoints/tiny/encoder"), help="frozen phi folder")
    d.add_argument("--data", type=Path, nargs="+", required=True,
                   help="demonstrations whose places follow the rule the VWM learned (not --place-spot random)")
    d.add_argument("--out", type=Path, required=True, help="folder for the policy with the refitted head")
    d.add_argument("--steps", type=int, default=2000)
    d.add_argument("--lr", type=float, default=1e-3)
    d.add_argument("--max-episodes", type=int, default=None, help="at most this many episodes of each dataset")
    d.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    d.set_defaults(func=cmd_train_destination)


def cmd_train_destination(args: argparse.Namespace) -> int:
    from hwm.models.vla.destination_vla import fit_destination

    set_threads(args.threads)
    report = fit_destination(args.policy, args.vwm, args.encoder, args.data, args.out, steps=args.steps, lr=args.lr,
                             max_episodes=args.max_episodes)
    print(json.dumps({k: report[k] for k in ("pairs", "before", "after")}, indent=1))
    print(f"policy saved to {args.out}")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from hwm.models.vla.configuration_vla import preset
    from hwm.training.vla import train_vla

    set_threads(args.threads)
    overrides = parse_overrides(args.set)
    overrides["variant"] = args.variant
    if args.encoder:
        overrides["encoder_path"] = args.encoder
    if args.data_weights is not None:
        overrides["data_weights"] = args.data_weights
    cfg = preset(args.preset, **overrides)
    out = args.out or Path("runs/vla") / args.variant
    path = train_vla(cfg, args.data, out, args.val_data, resume=not args.no_resume, max_minutes=args.max_minutes,
                     checkpoint_every=args.checkpoint_every, max_episodes=args.max_episodes)
    print(f"policy saved to {path}")
    return 0


def register_eval(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "vla", help="evaluate a guided VLA on single subtasks in the simulator",
        description="From held-out (EVAL-seed) layouts, run each primitive type (pick, take-out, place on each "
        "surface, put-in each container, open, close) with the correct a_{m+1} and the true f_goal: success per "
        "primitive, and completion-head precision/recall/F1 per step. --completion-data also scores the head "
        "on every frame of held-out episodes. --layouts 1 --primitive P --video-dir D runs one subtask with a video.",
    )
    p.add_argument("--model", type=Path, required=True, help="policy folder (RUN/model)")
    p.add_argument("--out", type=Path, default=None, help="default: the run folder's eval/")
    p.add_argument("--layouts", type=int, default=50, help="held-out layouts per primitive")
    p.add_argument("--split", choices=("eval", "valid"), default="eval",
                   help="layout seeds: eval (held out, for reported figures) or valid (for choosing inference "
                        "settings such as action_samples without looking at the eval layouts)")
    p.add_argument("--primitive", action="append", default=None, help="only these (e.g. 'pick table')")
    p.add_argument("--max-steps", type=int, default=250)
    p.add_argument("--encoder", default=None, help="frozen phi for f_goal (default: the policy's encoder_path)")
    p.add_argument("--vwm", default=None, help="use f_pred from this visual world model instead of the true f_goal")
    p.add_argument("--completion-data", type=Path, default=None, help="held-out dataset for completion F1")
    p.add_argument("--video-dir", type=Path, default=None, help="write one video per primitive here")
    p.add_argument("--probe-grounding", type=int, default=0, metavar="N",
                   help="also probe the grounding head on N held-out pick layouts, off the demonstrations' path "
                   "(gripper teleported beside the target) and on it (grounding_probe.json); --layouts 0 "
                   "for the probe alone")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="inference-only policy settings, e.g. n_action_steps=2 (actions executed per chunk) "
                        "num_denoise_steps=5 action_samples=4 (mean of 4 sampled chunks) fixed_noise=true (one noise "
                        "draw per subtask) noise_scale=0.5 (the flow's starting noise scaled; 0 = deterministic)")
    p.set_defaults(func=cmd_eval)


def cmd_eval(args: argparse.Namespace) -> int:
    from hwm.cli.args import parse_overrides
    from hwm.evaluation.vla import evaluate, format_report

    out = args.out or args.model.parent / "eval"
    report = []
    if args.completion_data:
        report.append(completion_report(args.model, args.completion_data, args.encoder))
    if args.probe_grounding > 0:
        report.append(grounding_probe_report(args.model, out, args.probe_grounding))
    if args.layouts > 0:
        summary = evaluate(args.model, out, layouts=args.layouts, max_steps=args.max_steps, workers=args.workers,
                           encoder_path=args.encoder, primitives=args.primitive, video_dir=args.video_dir,
                           vwm_path=args.vwm, overrides=parse_overrides(args.overrides), split=args.split)
        goal = f", f_pred from {args.vwm}" if args.vwm else ""
        which = "held-out" if args.split == "eval" else "VALID"
        report.append(format_report(f"{args.model} ({args.layouts} {which} layouts per primitive{goal})", summary))
    text = "\n\n".join(report)
    out.mkdir(parents=True, exist_ok=True)
    (out / ("vla_eval_fpred.md" if args.vwm else "vla_eval.md")).write_text(text + "\n")
    print(text)
    return 0


def grounding_probe_report(model: Path, out: Path, layouts: int) -> str:
    import torch

    from hwm.models.vla.policy_vla import VlaPolicy
    from hwm.models.vla.probe_vla import format_probe, probe_grounding

    torch.set_num_threads(2)
    probe = probe_grounding(VlaPolicy.load(model), layouts=layouts)
    out.mkdir(parents=True, exist_ok=True)
    (out / "grounding_probe.json").write_text(json.dumps(probe, indent=1))
    return format_probe(str(model), probe)


def completion_report(model: Path, data: Path, encoder_path: str | None) -> str:
    import torch

    from hwm.models.vla.data_vla import build_data, encode_goals
    from hwm.models.vla.policy_vla import load_policy_parts
    from hwm.training.vla import grounding_errors, validate

    torch.set_num_threads(2)
    net, normalizer, _ = load_policy_parts(model)
    cfg = net.cfg
    d = build_data(data, cfg, normalizer=normalizer, lead_in=False)
    goals = None
    if cfg.uses_goal:
        from hwm.models.encoder.modeling_encoder import load_frozen_encoder

        goals = encode_goals(d.goal_images, load_frozen_encoder(encoder_path or cfg.encoder_path))
    m = validate(net, d, goals, max_frames=10**9)
    text = (f"completion head on every frame of {data} ({len(d)} frames, {len(set(d.episode.tolist()))} episodes): "
            f"precision {m['val_done_precision']:.3f}, recall {m['val_done_recall']:.3f}, F1 {m['val_done_f1']:.3f}; "
            f"flow loss {m['val_flow']:.4f}")
    if net.grounding_head is not None and d.target is not None:
        g = grounding_errors(net, d, goals)
        m["grounding_first_frame"] = g
        text += ("\n\ngrounding at each subtask's first frame: the head's target offset (median cm) and keypoint 0 "
                 "against the target's image position (median px of the policy's image); chance = always the "
                 "mean:\n\n| primitive | n | offset error | chance | keypoint error | chance |\n"
                 "|---|---|---|---|---|---|\n")
        text += "\n".join(f"| {k} | {v['n']} | {v['median_cm']:.1f} | {v['chance_median_cm']:.1f} | "
                           f"{v.get('keypoint_median_px', float('nan')):.1f} | "
                           f"{v.get('keypoint_chance_px', float('nan')):.1f} |" for k, v in g.items())
    (model.parent / "completion.json").write_text(json.dumps(m, indent=1))
    return text
