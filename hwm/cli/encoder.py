"""``hwm train encoder``, ``hwm eval encoder`` and ``hwm data cache-features``."""

from __future__ import annotations

import argparse
from pathlib import Path

from hwm.cli import args as types
from hwm.cli.args import add_threads_argument, add_training_arguments, set_threads, typed_overrides


def register_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "encoder", help="pretrain the tiny frozen vision encoder φ (masked-patch reconstruction)",
        description="Self-supervised pretraining of the tiny SigLIP-architecture encoder on the frames of both "
        "cameras (masked-patch reconstruction; see hwm/models/encoder/modeling_encoder.py for why). Resumes "
        "from the newest checkpoint in --out; the frozen encoder is written to OUT/model. With --preset paper "
        "it only writes the config that points at a local SigLIP folder (--set pretrained_path=...).",
    )
    p.add_argument("--data", type=types.input_dir, nargs="+", required=True, help="dataset folder(s)")
    p.add_argument("--out", type=types.output_dir, default=Path("runs/encoder/tiny"))
    p.add_argument("--frame-stride", type=types.positive_int, default=2, help="use every n-th frame")
    p.add_argument("--max-episodes", type=types.positive_int, default=None)
    add_training_arguments(p, checkpoint_every=200, model="encoder")
    p.set_defaults(func=cmd_train)


def cmd_train(args: argparse.Namespace) -> int:
    set_threads(args.threads)
    from hwm.models.encoder.configuration_encoder import config_parts
    from hwm.models.encoder.modeling_encoder import VisionEncoder
    from hwm.training.encoder import train_encoder

    parts = config_parts(args.preset, **typed_overrides("encoder", args.preset, args.set))
    cfg, train = parts["model"], parts["training"]
    if cfg.backbone == "pretrained":
        path = VisionEncoder(cfg, train).save(args.out / "model")  # loads the checkpoint once: fails early if absent
    else:
        path = train_encoder(cfg, train, args.data, args.out, resume=not args.no_resume, max_minutes=args.max_minutes,
                             checkpoint_every=args.checkpoint_every, frame_stride=args.frame_stride,
                             max_episodes=args.max_episodes)
    print(f"encoder saved to {path}")
    return 0


def register_eval(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("encoder", help="reconstruction error of the tiny encoder and a PNG of reconstructions",
                       description="Masked-patch reconstruction error of a pretrained tiny encoder on a dataset's "
                       "frames, and a PNG of (masked input, reconstruction, original) rows.")
    p.add_argument("--model", type=types.input_dir, required=True,
                   help="run folder (with checkpoints/), the --out of training")
    p.add_argument("--data", type=types.input_dir, required=True, help="dataset folder")
    p.add_argument("--episodes", type=types.positive_int, default=5)
    add_threads_argument(p)
    p.set_defaults(func=cmd_eval)


def cmd_eval(args: argparse.Namespace) -> int:
    set_threads(args.threads)
    from hwm.evaluation.encoder import evaluate_encoder

    print(evaluate_encoder(args.model, args.data, args.episodes))
    return 0


def register_cache(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "cache-features", help="compute frozen-encoder φ features of every frame once, to disk",
        description="Encode every frame of both cameras with the frozen encoder and store the patch tokens and "
        "pooled vectors in fp16 safetensors, one file per episode (resumable). Read them with "
        "hwm.models.encoder.features.FeatureCache(path).tokens(episode, frame, camera).",
    )
    p.add_argument("dataset", type=types.input_dir, help="dataset folder")
    p.add_argument("--encoder", type=types.input_dir, required=True,
                   help="frozen encoder folder (OUT/model of `hwm train encoder`)")
    p.add_argument("--out", type=types.output_dir, default=None, help="default: DATASET/features/phi")
    p.add_argument("--batch-size", type=types.positive_int, default=256, help="frames per forward pass (default 256)")
    add_threads_argument(p)
    p.set_defaults(func=cmd_cache)


def cmd_cache(args: argparse.Namespace) -> int:
    set_threads(args.threads)
    import time

    from hwm.models.encoder.features import FeatureCache, cache_features

    t0 = time.time()
    out = cache_features(args.dataset, args.encoder, args.out, batch_size=args.batch_size)
    cache = FeatureCache(out)
    print(f"features of {len(cache)} episodes ({cache.num_tokens} tokens x {cache.dim}, cameras "
          f"{cache.cameras}) in {out} ({time.time() - t0:.0f} s)")
    return 0
