"""One training loop for every model, through ``accelerate`` so it runs unchanged on several GPUs.

Checkpoints (``run_dir/checkpoints/step-XXXXXX``) hold the model weights, the optimizer state and
the EMA weights in safetensors, plus ``trainer_state.json``; ``resume=True`` continues from the
newest one. Metrics go to ``run_dir/metrics.jsonl`` and a curve to ``run_dir/curve.png``.

Ctrl-C (SIGINT) ends the step in progress, saves a checkpoint at that step and raises
:class:`hwm.parallel.Interrupted` after one line saying how to resume (``hwm`` exits with status 130); the
same command then continues from that step and ends with the weights of an uninterrupted run. A second
Ctrl-C stops at once, without that checkpoint.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file
from tqdm import tqdm

from hwm.fileio import atomic_path
from hwm.parallel import RESUME, StopRequest, interrupted


@dataclass
class TrainConfig:
    steps: int = 1000
    lr: float = 1e-3
    weight_decay: float = 0.01
    warmup_steps: int = 50
    grad_clip: float = 1.0
    ema_decay: float = 0.0  # 0 disables EMA
    log_every: int = 10
    checkpoint_every: int = 200
    keep_checkpoints: int = 2
    seed: int = 0
    max_minutes: float | None = None  # stop (and checkpoint) after this wall time


def lr_at(step: int, cfg: TrainConfig) -> float:
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    progress = (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps)
    return cfg.lr * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, progress))))


def _flatten_optimizer(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    sd = opt.state_dict()
    tensors = {}
    for idx, st in sd["state"].items():
        for name, value in st.items():
            tensors[f"{idx}.{name}"] = torch.as_tensor(value).contiguous()
    return tensors, {"param_groups": sd["param_groups"]}


def _unflatten_optimizer(tensors: dict[str, torch.Tensor], meta: dict) -> dict:
    state: dict[int, dict] = {}
    for key, value in tensors.items():
        idx, name = key.split(".", 1)
        state.setdefault(int(idx), {})[name] = value
    return {"state": state, "param_groups": meta["param_groups"]}


class Trainer:
    """Runs ``loss_fn(model, batch) -> (loss, metrics)`` over an endless batch iterator."""

    def __init__(self, model: torch.nn.Module, cfg: TrainConfig, run_dir: str | Path,
                 params: list[torch.nn.Parameter] | None = None):
        from accelerate import Accelerator
        from accelerate.utils import set_seed

        set_seed(cfg.seed)
        self.cfg, self.run_dir = cfg, Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.accelerator = Accelerator(cpu=not torch.cuda.is_available())
        trainable = params if params is not None else [p for p in model.parameters() if p.requires_grad]
        # No weight decay on biases and norms (the vectors).
        groups = [{"params": [p for p in trainable if p.ndim >= 2], "weight_decay": cfg.weight_decay},
                  {"params": [p for p in trainable if p.ndim < 2], "weight_decay": 0.0}]
        self.optimizer = torch.optim.AdamW([g for g in groups if g["params"]], lr=cfg.lr, betas=(0.9, 0.95))
        self.model, self.optimizer = self.accelerator.prepare(model, self.optimizer)
        self.ema: dict[str, torch.Tensor] | None = None
        if cfg.ema_decay > 0:
            self.ema = {k: v.detach().clone() for k, v in self._raw().state_dict().items()
                        if v.dtype.is_floating_point}
        self.step = 0
        self.history: list[dict] = []

    def _raw(self) -> torch.nn.Module:
        return self.accelerator.unwrap_model(self.model)

    # ------------------------------------------------------------------ checkpoints
    @property
    def checkpoint_dir(self) -> Path:
        return self.run_dir / "checkpoints"

    def latest_checkpoint(self) -> Path | None:
        # A step-*.tmp folder is one being written (renamed when complete): never a checkpoint to resume from.
        done = sorted(p.parent for p in self.checkpoint_dir.glob("step-*/trainer_state.json")
                      if not p.parent.name.endswith(".tmp"))
        return done[-1] if done else None

    def save_checkpoint(self) -> Path:
        if not self.accelerator.is_main_process:
            return self.checkpoint_dir
        folder = self.checkpoint_dir / f"step-{self.step:07d}"
        tmp = folder.with_name(folder.name + ".tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        from hwm.models.io import save_weights

        save_weights(tmp, self._raw())
        opt_t, opt_meta = _flatten_optimizer(self.optimizer)
        save_file(opt_t, str(tmp / "optimizer.safetensors"))
        if self.ema is not None:
            save_file({k: v.contiguous() for k, v in self.ema.items()}, str(tmp / "ema.safetensors"))
        state = {"step": self.step, "optimizer": opt_meta, "history": self.history,
                 "rng": torch.get_rng_state().tolist()}
        (tmp / "trainer_state.json").write_text(json.dumps(state))
        shutil.rmtree(folder, ignore_errors=True)
        tmp.rename(folder)  # a checkpoint exists only once it is complete
        old = sorted(p for p in self.checkpoint_dir.glob("step-*") if not p.name.endswith(".tmp"))
        for p in old[: -self.cfg.keep_checkpoints]:
            shutil.rmtree(p, ignore_errors=True)
        return folder

    def resume(self) -> bool:
        folder = self.latest_checkpoint()
        if folder is None:
            return False
        from hwm.models.io import load_weights

        load_weights(folder, self._raw())
        state = json.loads((folder / "trainer_state.json").read_text())
        self.optimizer.load_state_dict(
            _unflatten_optimizer(load_file(str(folder / "optimizer.safetensors")), state["optimizer"]))
        if self.ema is not None and (folder / "ema.safetensors").is_file():
            self.ema = load_file(str(folder / "ema.safetensors"))
        torch.set_rng_state(torch.tensor(state["rng"], dtype=torch.uint8))
        self.step, self.history = state["step"], state["history"]
        return True

    def ema_state(self) -> dict[str, torch.Tensor]:
        """The weights to export: EMA if enabled, else the live weights."""
        sd = self._raw().state_dict()
        if self.ema is None:
            return sd
        return {k: self.ema.get(k, v) for k, v in sd.items()}

    # ------------------------------------------------------------------ training
    def fit(self, batches: Iterator, loss_fn: Callable, on_checkpoint: Callable | None = None) -> list[dict]:
        cfg = self.cfg
        t0 = time.time()
        bar = tqdm(total=cfg.steps, initial=self.step, desc="train", dynamic_ncols=True,
                   disable=not self.accelerator.is_main_process)
        self.model.train()
        log_f = (self.run_dir / "metrics.jsonl").open("a")
        try:
            with StopRequest() as stop:
                while self.step < cfg.steps:
                    self._train_step(next(batches), loss_fn, log_f, bar, t0)
                    out_of_time = cfg.max_minutes is not None and (time.time() - t0) / 60 > cfg.max_minutes
                    if self.step % cfg.checkpoint_every == 0 or self.step == cfg.steps or out_of_time:
                        if on_checkpoint:
                            on_checkpoint(self)  # e.g. validation metrics, recorded in this checkpoint
                        folder = self.save_checkpoint()
                        self.plot_curve()
                    elif stop.requested:
                        # No on_checkpoint here: validation may draw random numbers, and the resumed run must
                        # go on exactly as an uninterrupted one would from this step.
                        folder = self.save_checkpoint()
                        self.plot_curve()
                    if stop.requested:
                        bar.close()
                        raise interrupted(f"interrupted at step {self.step} of {cfg.steps}: checkpoint saved in "
                                          f"{folder}; {RESUME}")
                    if out_of_time:
                        break
        finally:
            bar.close()
            log_f.close()
        return self.history

    def _train_step(self, batch: Any, loss_fn: Callable, log_f: Any, bar: tqdm, t0: float) -> None:
        cfg = self.cfg
        for g in self.optimizer.param_groups:
            g["lr"] = lr_at(self.step, cfg)
        loss, metrics = loss_fn(self.model, batch)
        self.optimizer.zero_grad(set_to_none=True)
        self.accelerator.backward(loss)
        if cfg.grad_clip:
            self.accelerator.clip_grad_norm_(self.model.parameters(), cfg.grad_clip)
        self.optimizer.step()
        self.step += 1
        if self.ema is not None:
            with torch.no_grad():
                for k, v in self._raw().state_dict().items():
                    if k in self.ema:
                        self.ema[k].mul_(cfg.ema_decay).add_(v.detach(), alpha=1 - cfg.ema_decay)
        if self.step % cfg.log_every == 0 or self.step == cfg.steps:
            row = {"step": self.step, "loss": float(loss.detach()), "lr": lr_at(self.step - 1, cfg),
                   "minutes": (time.time() - t0) / 60,
                   **{k: float(v) for k, v in metrics.items()}}
            self.history.append(row)
            log_f.write(json.dumps(row) + "\n")
            log_f.flush()
            bar.set_postfix(loss=f"{row['loss']:.4f}")
        bar.update(1)

    def plot_curve(self) -> Path | None:
        if not self.history or not self.accelerator.is_main_process:
            return None
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 3.5))
        steps = [h["step"] for h in self.history]
        ax.plot(steps, [h["loss"] for h in self.history], label="train loss")
        for key in sorted({k for h in self.history for k in h if k.startswith("val_")}):
            pts = [(h["step"], h[key]) for h in self.history if key in h]
            ax.plot(*zip(*pts, strict=True), marker="o", label=key)
        ax.set_xlabel("step")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        path = self.run_dir / "curve.png"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=100)
        plt.close(fig)
        return path
