"""``hwm train vwm``, ``hwm train vwm-pixel`` and ``hwm eval vwm``."""

from __future__ import annotations

import argparse
from pathlib import Path

from hwm.cli import args as types
from hwm.cli.args import add_threads_argument, add_training_arguments, set_threads, typed_overrides


def register_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "vwm", help="train the visual world model on cached φ features",
        description="Flow matching in φ space (understanding + prediction Gemma experts; loss: SWD + flow MSE) "
        "from each subtask's obs, action, next logical state and q to the φ tokens of its goal keyframe. Needs "
        "`hwm data cache-features DATASET` first. Resumes from the newest checkpoint in --out; the usable model "
        "is written to OUT/model.",
    )
    p.add_argument("--data", type=types.input_dir, nargs="+", required=True,
                   help="one or more datasets, sampled as one (each with its DATA/features/phi cache)")
    p.add_argument("--cache", type=types.input_dir, default=None,
                   help="feature cache of a single --data (default DATA/features/phi)")
    p.add_argument("--val-data", type=types.input_dir, default=None, help="held-out dataset (with its feature cache)")
    p.add_argument("--out", type=types.output_dir, default=Path("runs/vwm/tiny"))
    add_training_arguments(p, checkpoint_every=250, model="vwm")
    p.set_defaults(func=cmd_train)

    x = sub.add_parser(
        "vwm-pixel", help="train the pixel-level variant (predicts the subgoal image)",
        description="A small FiLM-conditioned U-Net that predicts the goal camera's subgoal image from obs_m, the "
        "action/next-state text and q (L1 loss); its φ features serve as the goal in `hwm eval vwm --pixel`.",
    )
    x.add_argument("--data", type=types.input_dir, required=True, help="dataset folder")
    x.add_argument("--out", type=types.output_dir, default=Path("runs/vwm/pixel"))
    add_training_arguments(x, checkpoint_every=250, preset_help="micro or tiny", model="vwm-pixel")
    x.set_defaults(func=cmd_train_pixel)


def cmd_train(args: argparse.Namespace) -> int:
    set_threads(args.threads)
    from hwm.models.vwm.configuration_vwm import config_parts
    from hwm.training.vwm import train_vwm

    parts = config_parts(args.preset, **typed_overrides("vwm", args.preset, args.set))
    path = train_vwm(parts["model"], parts["training"], args.data, args.out, args.cache, args.val_data,
                     resume=not args.no_resume, max_minutes=args.max_minutes, checkpoint_every=args.checkpoint_every,
                     inference=parts["inference"])
    print(f"model saved to {path}")
    return 0


def cmd_train_pixel(args: argparse.Namespace) -> int:
    set_threads(args.threads)
    from hwm.models.vwm.configuration_pixel import config_parts
    from hwm.training.pixel_vwm import train_pixel

    parts = config_parts(args.preset, **typed_overrides("vwm-pixel", args.preset, args.set))
    path = train_pixel(parts["model"], parts["training"], args.data, args.out, resume=not args.no_resume,
                       max_minutes=args.max_minutes, checkpoint_every=args.checkpoint_every)
    print(f"model saved to {path}")
    return 0


def register_eval(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "vwm", help="evaluate latent subgoals (and the pixel variant, state estimator) on held-out episodes",
        description="On held-out episodes (default: LoHo-scene episodes with EVAL seeds): cosine similarity and "
        "sliced Wasserstein distance between f_pred and f_goal, retrieval top-1 among the episode's keyframes, "
        "against 'goal = current features' and 'goal = mean goal of the action type'; the same for the "
        "pixel-level variant; state-estimator per-atom F1 and exact-state accuracy at subtask boundaries; one "
        "query's latency; a PNG of obs_m / true subgoal / nearest keyframe to f_pred.",
    )
    p.add_argument("--model", type=types.input_dir, required=True, help="model folder (OUT/model of `hwm train vwm`)")
    p.add_argument("--data", type=types.input_dir, required=True, help="held-out dataset (with its feature cache)")
    p.add_argument("--train-data", type=types.input_dir, required=True,
                   help="training dataset (cached), for the mean-goal baseline")
    p.add_argument("--pixel", type=types.input_dir, default=None, help="pixel-level variant model folder")
    p.add_argument("--state", type=types.input_dir, default=None, help="state estimator model folder")
    p.add_argument("--encoder", type=types.input_dir, default=None,
                   help="φ for the pixel variant (default: the cache's)")
    p.add_argument("--spread-samples", type=types.non_negative_int, default=0, metavar="K",
                   help="also draw K flow samples per subtask and report their spread (1 - mean pairwise cosine) "
                   "as a subgoal confidence: how well it separates retrieval misses from hits (AUROC), and the "
                   "metrics split by whether the subtask's symbolic state occurs in --train-data (default 0: off)")
    p.add_argument("--out", type=types.output_dir, default=Path("runs/vwm/eval"))
    add_threads_argument(p)
    p.set_defaults(func=cmd_eval)


def cmd_eval(args: argparse.Namespace) -> int:
    set_threads(args.threads)
    from hwm.evaluation.vwm import evaluate_vwm, format_report

    r = evaluate_vwm(args.model, args.data, args.train_data, args.out, pixel_model=args.pixel,
                     encoder_path=args.encoder, state_model=args.state, spread_samples=args.spread_samples)
    print(format_report(r))
    print(f"\nfull results: {args.out}/vwm_eval.json, figure: {r['png']}")
    return 0
