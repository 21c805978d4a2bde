"""``hwm train vla`` and ``hwm eval vla``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hwm.cli import args as types
from hwm.cli.args import add_training_arguments, add_workers_argument, set_help, set_threads, typed_overrides


def register_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "vla", help="train the guided VLA policy (a variant)",
        description="Flow-matching training of the guided VLA with its completion head on a synchronized dataset. "
        "Variants: unguided (full instruction, whole episodes), language (subtask sentence), logic (a_{m+1}), "
        "hwm (a_{m+1} + phi goal tokens). Resumes from the newest checkpoint in --out; the usable policy is "
        "written to OUT/model at every checkpoint. Config fields (model, training, inference): "
        "`hwm config show vla`.",
        epilog="example: hwm train vla --variant logic --data runs/data/short --val-data runs/data/valid "
        "--out runs/vla/logic --set steps=4000 n_action_steps=2",
    )
    p.add_argument("--variant", choices=("unguided", "language", "logic", "hwm"), required=True)
    p.add_argument("--data", type=types.input_dir, nargs="+", required=True,
                   help="one or more datasets (e.g. demonstrations + `hwm data recover` output); the first one's "
                   "statistics normalize all of them")
    p.add_argument("--val-data", type=types.input_dir, default=None, help="held-out dataset for validation metrics")
    p.add_argument("--out", type=types.output_dir, default=None, help="run folder (default runs/vla/VARIANT)")
    p.add_argument("--encoder", type=types.input_dir, default=None,
                   help="frozen phi folder (hwm variant, or image_tokenizer=phi), e.g. checkpoints/tiny/encoder")
    p.add_argument("--max-episodes", type=types.positive_int, default=None,
                   help="at most this many episodes of each dataset")
    add_training_arguments(p, checkpoint_every=500, model="vla")
    p.set_defaults(func=cmd_train)


def cmd_train(args: argparse.Namespace) -> int:
    from hwm.models.vla.configuration_vla import config_parts
    from hwm.training.vla import train_vla

    set_threads(args.threads)
    overrides = typed_overrides("vla", args.preset, args.set)
    overrides["variant"] = args.variant
    parts = config_parts(args.preset, **overrides)
    out = args.out or Path("runs/vla") / args.variant
    encoder = str(args.encoder) if args.encoder else None
    path = train_vla(parts["model"], parts["training"], args.data, out, args.val_data, encoder_path=encoder,
                     inference=parts["inference"], resume=not args.no_resume, max_minutes=args.max_minutes,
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
    p.add_argument("--model", type=types.input_dir, required=True, help="policy folder (RUN/model)")
    p.add_argument("--out", type=types.output_dir, default=None,
                   help="report folder (default runs/eval-vla/MODEL_NAME)")
    p.add_argument("--layouts", type=types.non_negative_int, default=50,
                   help="held-out layouts per primitive (0: only --completion-data)")
    p.add_argument("--split", choices=("eval", "valid"), default="eval",
                   help="layout seeds: eval (held out, for reported figures) or valid (for choosing inference "
                        "settings such as n_action_steps without looking at the eval layouts)")
    p.add_argument("--primitive", action="append", default=None, help="only these (e.g. 'pick table')")
    p.add_argument("--max-steps", type=types.positive_int, default=250)
    p.add_argument("--encoder", type=types.input_dir, default=None,
                   help="frozen phi for f_goal (default: the policy's encoder_path)")
    p.add_argument("--vwm", type=types.input_dir, default=None,
                   help="use f_pred from this visual world model instead of the true f_goal")
    p.add_argument("--completion-data", type=types.input_dir, default=None, help="held-out dataset for completion F1")
    p.add_argument("--video-dir", type=types.output_dir, default=None, help="write one video per primitive here")
    add_workers_argument(p)
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", dest="overrides",
                   type=types.inference_setting,
                   help="inference settings of the trained policy in place of its own, e.g. n_action_steps=2 "
                        "num_denoise_steps=5; " + set_help("vla"))
    p.add_check(_something_to_evaluate)
    p.set_defaults(func=cmd_eval)


def _something_to_evaluate(args: argparse.Namespace) -> str | None:
    if args.layouts == 0 and args.completion_data is None:
        return "--layouts 0 without --completion-data evaluates nothing; give layouts, a dataset or both"
    return None


def cmd_eval(args: argparse.Namespace) -> int:
    from hwm.evaluation.vla import evaluate, format_report

    out = args.out or Path("runs/eval-vla") / args.model.name
    encoder = str(args.encoder) if args.encoder else None
    vwm = str(args.vwm) if args.vwm else None
    report = []
    if args.completion_data:
        report.append(completion_report(args.model, args.completion_data, encoder, out))
    if args.layouts > 0:
        summary = evaluate(args.model, out, layouts=args.layouts, max_steps=args.max_steps, workers=args.workers,
                           encoder_path=encoder, primitives=args.primitive, video_dir=args.video_dir,
                           vwm_path=vwm, overrides=types.inference_overrides(args.overrides), split=args.split)
        goal = f", f_pred from {args.vwm}" if args.vwm else ""
        which = "held-out" if args.split == "eval" else "VALID"
        report.append(format_report(f"{args.model} ({args.layouts} {which} layouts per primitive{goal})", summary))
    text = "\n\n".join(report)
    out.mkdir(parents=True, exist_ok=True)
    (out / ("vla_eval_fpred.md" if args.vwm else "vla_eval.md")).write_text(text + "\n")
    print(text)
    return 0


def completion_report(model: Path, data: Path, encoder_path: str | None, out: Path, threads: int = 1) -> str:
    import torch

    from hwm.models.vla.data_vla import build_data, encode_goals
    from hwm.models.vla.policy_vla import load_policy_parts
    from hwm.training.vla import grounding_errors, validate

    torch.set_num_threads(threads)
    net, normalizer, _ = load_policy_parts(model)
    cfg, training = net.cfg, net.training_cfg
    d = build_data(data, cfg, normalizer=normalizer)
    goals = None
    if cfg.uses_goal:
        from hwm.models.encoder.modeling_encoder import load_frozen_encoder

        goals = encode_goals(d.goal_images, load_frozen_encoder(encoder_path or net.derived.encoder_path))
    m = validate(net, d, goals, training, max_frames=10**9)
    text = (f"completion head on every frame of {data} ({len(d)} frames, {len(set(d.episode.tolist()))} episodes): "
            f"precision {m['val_done_precision']:.3f}, recall {m['val_done_recall']:.3f}, F1 {m['val_done_f1']:.3f}; "
            f"flow loss {m['val_flow']:.4f}")
    if d.target is not None:
        g = grounding_errors(net, d, training, goals)
        m["grounding_first_frame"] = g
        text += ("\n\ngrounding at each subtask's first frame: the head's target offset (median cm) and keypoint 0 "
                 "against the target's image position (median px of the policy's image); chance = always the "
                 "mean:\n\n| primitive | n | offset error | chance | keypoint error | chance |\n"
                 "|---|---|---|---|---|---|\n")
        text += "\n".join(f"| {k} | {v['n']} | {v['median_cm']:.1f} | {v['chance_median_cm']:.1f} | "
                           f"{v.get('keypoint_median_px', float('nan')):.1f} | "
                           f"{v.get('keypoint_chance_px', float('nan')):.1f} |" for k, v in g.items())
    out.mkdir(parents=True, exist_ok=True)
    (out / "completion.json").write_text(json.dumps(m, indent=1))
    return text
