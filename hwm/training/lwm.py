"""Supervised fine-tuning of the logical world model on CoT traces (``hwm train lwm``)."""

from __future__ import annotations

import json
import logging
import random
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path

import torch

from hwm.data.traces import TraceRecord, read_jsonl, with_missing
from hwm.errors import HwmError
from hwm.models.lwm.configuration_lwm import LwmConfig, LwmInferenceConfig, LwmTrainingConfig
from hwm.models.lwm.modeling_lwm import LogicalWorldModel
from hwm.training.loop import PlannedBatches, TrainConfig, Trainer, seed_everything

log = logging.getLogger(__name__)


def load_records(folder: str | Path, style: str) -> list[TraceRecord]:
    folder = Path(folder)
    files = sorted(folder.glob("*.jsonl")) if folder.is_dir() else [folder]
    if not files or not files[0].exists():
        raise HwmError(f"no trace files (*.jsonl) in {folder}; make them with `hwm data traces`")
    records = [r for f in files for r in read_jsonl(f)]
    if style == "cot":
        return [r for r in records if r.kind in ("search", "judge")]
    return [r for r in records if r.kind == "plan" and r.meta.get("style") == "language"]


def _batches(examples: list, batch_size: int, seed: int, collate, skip: int = 0) -> PlannedBatches:
    """Endless batches of similar length (less padding), in a seeded random order. ``skip`` (or the stream's
    ``skip(n)``, which the trainer calls on resume) passes over the first batches without building them: a
    resumed run goes on with the batches it had not seen."""
    order = sorted(range(len(examples)), key=lambda i: len(examples[i][0]))
    buckets = [order[i:i + batch_size] for i in range(0, len(order), batch_size)]

    def plans() -> Iterator[list[int]]:
        rng = random.Random(seed)
        while True:
            rng.shuffle(buckets)
            yield from buckets

    stream = PlannedBatches(plans(), lambda b: collate([examples[i] for i in b]))
    stream.skip(skip)
    return stream


def train_lwm(cfg: LwmConfig, train: LwmTrainingConfig, traces: str | Path, out: str | Path,
              val_traces: str | Path | None = None, resume: bool = True, max_minutes: float | None = None,
              checkpoint_every: int = 250, inference: LwmInferenceConfig | None = None) -> Path:
    from hwm.models.lwm.tokenizer_lwm import load_tokenizer, object_vocabulary, train_tokenizer

    out = Path(out)
    seed_everything(train.seed)  # a pretrained backbone's LoRA weights start from the global generator
    records = load_records(traces, cfg.style)
    if not records:
        raise HwmError(f"no {cfg.style} records in {traces}")
    if train.search_repeats > 1:
        records += [r for r in records if r.kind == "search"] * (train.search_repeats - 1)
    tok_dir = out / "tokenizer"
    if cfg.backbone == "tiny":
        if (tok_dir / "tokenizer.json").is_file():
            tokenizer = load_tokenizer(tok_dir)
        else:
            shown = with_missing if cfg.prompt_missing else str  # the text prompt_ids will read
            tokenizer = train_tokenizer((shown(r.prompt) + r.completion for r in records), object_vocabulary())
            tokenizer.save_pretrained(str(tok_dir))
    else:
        from transformers import AutoTokenizer

        tokenizer = AutoTokenizer.from_pretrained(cfg.pretrained_path)
    model = LogicalWorldModel(cfg, tokenizer, training=train, inference=inference)
    encoded = [model.encode(r.prompt, r.completion) for r in records]
    examples = [e for e in encoded if e is not None]
    dropped = len(encoded) - len(examples)
    val = []
    if val_traces:
        val = [e for e in (model.encode(r.prompt, r.completion) for r in load_records(val_traces, cfg.style))
               if e is not None]
        random.Random(0).shuffle(val)
        val = val[:256]
    n_tokens = sum(len(x) for x, _ in examples)
    info = {"records": len(records), "dropped_too_long": dropped, "tokens": n_tokens,
            "parameters": model.num_parameters, "vocab": len(tokenizer),
            "config": {"model": asdict(cfg), "training": asdict(train)}}
    out.mkdir(parents=True, exist_ok=True)
    (out / "data_info.json").write_text(json.dumps(info, indent=2))
    log.info("lwm: %.2fM parameters, %d records (%.1fM tokens, %d too long), vocab %d", model.num_parameters / 1e6,
             len(examples), n_tokens / 1e6, dropped, len(tokenizer))
    tcfg = TrainConfig(steps=train.steps, lr=train.lr, warmup_steps=train.warmup_steps, seed=train.seed,
                       checkpoint_every=checkpoint_every, max_minutes=max_minutes, log_every=10)
    trainer = Trainer(model, tcfg, out)
    if resume and trainer.resume():
        log.info("resumed from step %d", trainer.step)

    def loss_fn(m, batch):
        return m.loss(batch), {}

    def on_checkpoint(tr: Trainer) -> None:
        raw: LogicalWorldModel = tr._raw()
        if val:
            raw.eval()
            with torch.no_grad():
                losses = [raw.loss(raw.collate(val[i:i + 32])).item() for i in range(0, len(val), 32)]
            raw.train()
            tr.history[-1]["val_loss"] = sum(losses) / len(losses)
            log.info("step %d: val loss %.4f", tr.step, tr.history[-1]["val_loss"])
        raw.save(out / "model")  # the latest usable model, also mid-training

    trainer.fit(_batches(examples, train.batch_size, train.seed, model.collate), loss_fn, on_checkpoint)
    trainer.plot_curve()
    return out / "model"
