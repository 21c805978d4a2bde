"""``hwm train state`` and ``hwm eval state``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hwm.cli import args as types
from hwm.cli.args import add_threads_argument, add_training_arguments, set_threads, typed_overrides


def register_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "state", help="train the tiny logical state estimator on cached φ features",
        description="A small classifier over each scene's candidate atoms from the φ tokens of both cameras and q "
        "(needs `hwm data cache-features` for every dataset). The usable model is written to OUT/model.",
    )
    p.add_argument("--data", type=types.input_dir, nargs="+", required=True,
                   help="dataset folder(s), with cached features")
    p.add_argument("--val-data", type=types.input_dir, default=None,
                   help="held-out dataset: accuracy at subtask boundaries")
    p.add_argument("--out", type=types.output_dir, default=Path("runs/state/tiny"))
    add_training_arguments(p, checkpoint_every=250, model="state",
                           preset_help="micro or tiny (paper = a VLM, not trained here)")
    p.set_defaults(func=cmd_train)


def cmd_train(args: argparse.Namespace) -> int:
    set_threads(args.threads)
    from hwm.models.state.configuration_state import config_parts
    from hwm.training.state import train_state

    parts = config_parts(args.preset, **typed_overrides("state", args.preset, args.set))
    path = train_state(parts["model"], parts["training"], args.data, args.out, resume=not args.no_resume,
                       max_minutes=args.max_minutes, checkpoint_every=args.checkpoint_every,
                       val_dataset=args.val_data)
    print(f"model saved to {path}")
    return 0


def register_eval(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("state", help="state estimator: per-atom F1 and exact-state accuracy at subtask boundaries",
                       description="Evaluate the tiny state estimator on the frames at subtask boundaries (first "
                       "frame of each subtask, keyframes, last frame) of a held-out dataset with cached features.")
    p.add_argument("--model", type=types.input_dir, required=True, help="model folder (OUT/model of `hwm train state`)")
    p.add_argument("--data", type=types.input_dir, required=True, help="held-out dataset, with cached features")
    p.add_argument("--all-frames", action="store_true", help="every frame, not only subtask boundaries")
    add_threads_argument(p)
    p.set_defaults(func=cmd_eval)


def cmd_eval(args: argparse.Namespace) -> int:
    set_threads(args.threads)
    from hwm.models.state.modeling_state import StateClassifier
    from hwm.training.state import evaluate_frames, load_frames

    clf = StateClassifier.load(args.model)
    r = evaluate_frames(clf, load_frames(args.data, None, clf.cfg, clf, 1, boundaries_only=not args.all_frames))
    print(f"{r['frames']} frames: exact-state accuracy {r['exact_structured']:.1%} (structured), "
          f"{r['exact_threshold']:.1%} (threshold 0.5); macro per-atom F1 {r['macro_f1']:.3f}")
    for a, f in r["per_atom_f1"].items():
        print(f"  {a:45s} F1 {f:.3f}  (support {r['support'][a]})")
    print(json.dumps(r["errors"][:5], indent=1))
    return 0
