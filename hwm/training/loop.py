"""One training loop for every model, through ``accelerate`` so it runs unchanged on several GPUs.

Checkpoints (``run_dir/checkpoints/step-XXXXXX``) hold the model weights, the optimizer state and
the EMA weights in safetensors, plus ``trainer_state.json``; ``resume=True`` continues from the
newest one. Metrics go to ``run_dir/metrics.jsonl`` and a curve to ``run_dir/curve.png``.

Ctrl-C (SIGINT) ends the step in progress, saves a checkpoint at that step and raises
:class:`hwm.parallel.Interrupted` after one line saying how to resume (``hwm`` exits with status 130); the
same command then continues from that step and ends with the weights of an uninterrupted run. A second
Ctrl-C stops at once, without that checkpoint.

A resumed run is bit-identical to an uninterrupted one because a checkpoint also holds every random state
training reads: the global torch (CPU and CUDA), numpy and python generators (dropout, masks, flow-matching
noise and times) and the batch stream's position. A stream with ``state_dict``/``load_state_dict``
(:class:`RandomBatches`) is put back where it was; one with ``skip(n)`` (:class:`PlannedBatches`) passes
over the batches already trained on without building them; any other iterator is replayed. The callback run
at checkpoints (validation) sees the random states but leaves them as they were, so validating, or a
checkpoint taken early (``max_minutes``, Ctrl-C), changes nothing in the training itself.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import random
import shutil
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from tqdm import tqdm

from hwm.fileio import atomic_path
from hwm.parallel import RESUME, StopRequest, interrupted

log = logging.getLogger(__name__)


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


# ---------------------------------------------------------------------------------------------- random states
RandomGenerator = np.random.Generator | torch.Generator | random.Random


def _to_json(value: Any) -> Any:
    """Random states as JSON: numpy arrays (an MT19937 key) tagged so they come back as arrays."""
    if isinstance(value, np.ndarray):
        return {"ndarray": value.tolist(), "dtype": str(value.dtype)}
    if isinstance(value, dict):
        return {k: _to_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_to_json(v) for v in value]
    return value


def _from_json(value: Any) -> Any:
    if isinstance(value, dict):
        if set(value) == {"ndarray", "dtype"}:
            return np.asarray(value["ndarray"], dtype=value["dtype"])
        return {k: _from_json(v) for k, v in value.items()}
    return value


def rng_state(gen: RandomGenerator) -> Any:
    """The state of one generator, as JSON-ready values."""
    if isinstance(gen, torch.Generator):
        return gen.get_state().tolist()
    if isinstance(gen, random.Random):
        version, internal, gauss = gen.getstate()
        return [version, list(internal), gauss]
    return _to_json(gen.bit_generator.state)


def set_rng_state(gen: RandomGenerator, state: Any) -> None:
    if isinstance(gen, torch.Generator):
        gen.set_state(torch.tensor(state, dtype=torch.uint8))
    elif isinstance(gen, random.Random):
        gen.setstate((state[0], tuple(state[1]), state[2]))
    else:
        gen.bit_generator.state = _from_json(state)


def global_rng_state() -> dict[str, Any]:
    """The process-wide generators: torch (CPU and every CUDA device), numpy's legacy one, python's."""
    name, key, pos, has_gauss, gauss = np.random.get_state()
    version, internal, py_gauss = random.getstate()
    return {"torch": torch.get_rng_state().tolist(),
            "cuda": [s.tolist() for s in torch.cuda.get_rng_state_all()] if torch.cuda.is_available() else [],
            "numpy": [name, key.tolist(), pos, has_gauss, gauss], "python": [version, list(internal), py_gauss]}


def set_global_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(torch.tensor(state["torch"], dtype=torch.uint8))
    cuda = state.get("cuda") or []
    if cuda and torch.cuda.is_available() and len(cuda) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all([torch.tensor(s, dtype=torch.uint8) for s in cuda])
    name, key, pos, has_gauss, gauss = state["numpy"]
    np.random.set_state((name, np.asarray(key, dtype=np.uint32), pos, has_gauss, gauss))
    version, internal, py_gauss = state["python"]
    random.setstate((version, tuple(internal), py_gauss))


@contextlib.contextmanager
def rng_kept() -> Iterator[None]:
    """Run a block (validation) without it moving the global random states training reads."""
    state = global_rng_state()
    try:
        yield
    finally:
        set_global_rng_state(state)


def seed_everything(seed: int) -> None:
    """Seed every global generator (python, numpy, torch, CUDA). A trainer calls it before it builds its model
    or reads its data, so a run's initial weights do not depend on what ran before it in the process (the
    stages of a recipe skipped on a rerun, say)."""
    from accelerate.utils import set_seed

    set_seed(seed)


# ---------------------------------------------------------------------------------------------- batch streams
@runtime_checkable
class StatefulStream(Protocol):
    """A batch stream whose position a checkpoint records and a resumed run puts back."""

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


class RandomBatches:
    """Endless batches ``draw()`` whose randomness all comes from the generators ``rngs`` (each batch drawn
    afresh, nothing else carried from one to the next): the stream's state is theirs."""

    def __init__(self, draw: Callable[[], Any], **rngs: RandomGenerator):
        self.draw, self.rngs = draw, rngs

    def __iter__(self) -> RandomBatches:
        return self

    def __next__(self) -> Any:
        return self.draw()

    def state_dict(self) -> dict[str, Any]:
        return {name: rng_state(g) for name, g in self.rngs.items()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if set(state) != set(self.rngs):
            raise ValueError(f"batch stream state of generators {sorted(state)}, expected {sorted(self.rngs)}")
        for name, g in self.rngs.items():
            set_rng_state(g, state[name])


class PlannedBatches:
    """Endless batches ``build(plan)`` of an endless, cheap iterator of plans (the indices of each batch, epoch
    after epoch). ``skip(n)`` passes over n batches drawing only their plans: how a resumed run gets to the
    batches it had not trained on."""

    def __init__(self, plans: Iterable[Any], build: Callable[[Any], Any]):
        self.plans, self.build = iter(plans), build

    def __iter__(self) -> PlannedBatches:
        return self

    def __next__(self) -> Any:
        return self.build(next(self.plans))

    def skip(self, n: int) -> None:
        for _ in range(n):
            next(self.plans)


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
        self._stream: Iterator | None = None  # the batch stream of fit(), whose position checkpoints record
        # What resume() read, put back when fit() starts: the random states are those of the step after the
        # checkpoint, so nothing between resume() and fit() may draw from them.
        self._pending: dict[str, Any] | None = None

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
        stream = self._stream.state_dict() if isinstance(self._stream, StatefulStream) else None
        # "rng" (the torch CPU state) stays where older versions read it; "rngs" holds every generator.
        state = {"step": self.step, "optimizer": opt_meta, "history": self.history,
                 "rng": torch.get_rng_state().tolist(), "rngs": global_rng_state(), "batches": stream}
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
            device = next(iter(self.ema.values())).device
            self.ema = {k: v.to(device) for k, v in load_file(str(folder / "ema.safetensors")).items()}
        self.step, self.history = state["step"], state["history"]
        if "rngs" not in state:
            log.warning("%s was saved by an older version without the numpy and python random states or the batch "
                        "stream's position: the batches are replayed from the start and the torch random state is "
                        "restored, but the run may not end exactly as an uninterrupted one", folder)
        self._pending = {"rngs": state.get("rngs"), "torch": state["rng"], "batches": state.get("batches"),
                         "folder": folder}
        return True

    def _restore_position(self, batches: Iterator) -> None:
        """Put the batch stream and the random states where the checkpoint left them."""
        pending, self._pending = self._pending, None
        if pending is None or self.step == 0:
            return
        if pending["batches"] is not None and isinstance(batches, StatefulStream):
            batches.load_state_dict(pending["batches"])
        elif callable(getattr(batches, "skip", None)):
            batches.skip(self.step)
        else:
            # A stream that cannot say where it was: draw the batches already trained on again (exact for a
            # seeded stream; any global random number they draw is overwritten just below).
            log.info("replaying %d batches to resume the batch stream of %s", self.step, pending["folder"])
            for _ in range(self.step):
                next(batches)
        if pending["rngs"] is not None:
            set_global_rng_state(pending["rngs"])
        else:
            torch.set_rng_state(torch.tensor(pending["torch"], dtype=torch.uint8))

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
        self._stream = batches
        self._restore_position(batches)
        log_f = (self.run_dir / "metrics.jsonl").open("a")
        try:
            with StopRequest() as stop:
                while self.step < cfg.steps:
                    loss, metrics = self._train_step(next(batches), loss_fn)
                    out_of_time = cfg.max_minutes is not None and (time.time() - t0) / 60 > cfg.max_minutes
                    scheduled = self.step % cfg.checkpoint_every == 0 or self.step == cfg.steps or out_of_time
                    # A checkpoint's callback records its metrics in the last row: make sure it is this step's.
                    self._log(loss, metrics, log_f, bar, t0, force=scheduled and on_checkpoint is not None)
                    if scheduled:
                        if on_checkpoint:
                            with rng_kept():  # validation must not move the random states training reads
                                on_checkpoint(self)  # e.g. validation metrics, recorded in this checkpoint
                        folder = self.save_checkpoint()
                        self.plot_curve()
                    elif stop.requested:
                        # No on_checkpoint here: Ctrl-C asks for a quick stop, not a validation.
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

    def _train_step(self, batch: Any, loss_fn: Callable) -> tuple[torch.Tensor, dict]:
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
        return loss, metrics

    def _log(self, loss: torch.Tensor, metrics: dict, log_f: Any, bar: tqdm, t0: float, force: bool = False) -> None:
        cfg = self.cfg
        if force or self.step % cfg.log_every == 0 or self.step == cfg.steps:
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
