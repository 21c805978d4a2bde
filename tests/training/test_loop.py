import itertools
import json
import random

import numpy as np
import pytest
import torch

from hwm.training.loop import PlannedBatches, RandomBatches, TrainConfig, Trainer

X = torch.linspace(-1, 1, 48).reshape(16, 3)
Y = X @ torch.tensor([[1.0], [-2.0], [0.5]])
CFG = TrainConfig(steps=6, lr=5e-2, warmup_steps=1, checkpoint_every=2, log_every=1, ema_decay=0.9)


class Killed(Exception):
    pass


def _batches(kill_after: int | None = None):
    for i in itertools.count():
        if kill_after is not None and i == kill_after:
            raise Killed  # the process dies while fetching the next batch
        yield X


def _loss(m, batch):
    return (m(batch) - Y).pow(2).mean(), {}


def _trainer(run_dir, seed: int) -> Trainer:
    torch.manual_seed(seed)
    return Trainer(torch.nn.Linear(3, 1), CFG, run_dir)


def test_a_run_killed_mid_way_resumes_and_ends_where_an_uninterrupted_one_does(tmp_path):
    whole = _trainer(tmp_path / "whole", seed=0)
    whole.fit(_batches(), _loss)
    assert whole.history[-1]["loss"] < whole.history[0]["loss"]
    with pytest.raises(Killed):
        _trainer(tmp_path / "killed", seed=0).fit(_batches(kill_after=5), _loss)  # newest checkpoint: step 4
    resumed = _trainer(tmp_path / "killed", seed=123)  # a new process: other initial weights, other random state
    assert resumed.resume() and resumed.step == 4
    resumed.fit(_batches(), _loss)
    for name, value in whole.ema_state().items():
        assert torch.allclose(value, resumed.ema_state()[name], atol=1e-6), name
    assert torch.allclose(whole._raw().weight, resumed._raw().weight, atol=1e-6)


def _noisy_net() -> torch.nn.Module:
    return torch.nn.Sequential(torch.nn.Linear(3, 8), torch.nn.Dropout(0.3), torch.nn.Linear(8, 1))


def _stream(kind: str, kill_after: int | None = None):
    """Batches with randomness of their own: a noisy subset of X, drawn from a seeded generator."""
    count = itertools.count()

    def check() -> None:
        if next(count) == kill_after:
            raise Killed

    if kind == "random":  # a fresh draw per batch from its generators: the state is theirs
        rng, gen, py = np.random.default_rng(1), torch.Generator().manual_seed(2), random.Random(3)

        def draw():
            check()
            idx = torch.from_numpy(rng.choice(len(X), 8))
            return idx, X[idx] + 0.1 * torch.randn(8, 3, generator=gen) * py.random()

        return RandomBatches(draw, rng=rng, gen=gen, py=py)

    def plans():  # epochs of a seeded order: cheap to draw again
        g = torch.Generator().manual_seed(4)
        while True:
            yield from torch.randperm(len(X), generator=g).split(5)

    def build(idx):
        check()
        return idx, X[idx]

    if kind == "planned":
        return PlannedBatches(plans(), build)
    return (build(idx) for idx in plans())  # a plain iterator: replayed on resume


def _noisy_loss(m, batch):
    """Reads every global generator, as dropout, masks, flow-matching noise or an augmentation would."""
    idx, x = batch
    noise = torch.randn_like(x) * 0.01 + float(np.random.rand()) * 0.01 + random.random() * 0.01
    return (m(x + noise) - Y[idx]).pow(2).mean(), {}


def _validate(trainer: Trainer) -> None:
    torch.rand(3), np.random.rand(), random.random()  # validation draws random numbers too


def _another_process(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed)
    random.seed(seed)


def _tensors(trainer: Trainer) -> dict[str, torch.Tensor]:
    return {**trainer._raw().state_dict(), **{f"ema.{k}": v for k, v in trainer.ema_state().items()},
            **{f"opt.{i}.{k}": v for i, st in trainer.optimizer.state_dict()["state"].items() for k, v in st.items()}}


def _assert_identical(a: Trainer, b: Trainer) -> None:
    ta, tb = _tensors(a), _tensors(b)
    assert ta.keys() == tb.keys()
    differ = [k for k in ta if not torch.equal(ta[k], tb[k])]
    assert not differ, differ


@pytest.mark.parametrize("kind", ["random", "planned", "plain"])
def test_every_random_state_and_the_batch_stream_go_on_where_a_killed_run_stopped(tmp_path, kind):
    torch.set_num_threads(1)
    _another_process(0)
    whole = Trainer(_noisy_net(), CFG, tmp_path / "whole")
    whole.fit(_stream(kind), _noisy_loss, _validate)
    _another_process(0)
    with pytest.raises(Killed):
        Trainer(_noisy_net(), CFG, tmp_path / "killed").fit(_stream(kind, kill_after=5), _noisy_loss, _validate)
    _another_process(7)  # a new process: other weights, other global random states
    resumed = Trainer(_noisy_net(), CFG, tmp_path / "killed")
    assert resumed.resume() and resumed.step == 4
    torch.rand(5)  # drawn between resume() and fit(): not from the restored states
    resumed.fit(_stream(kind), _noisy_loss, _validate)
    _assert_identical(whole, resumed)


def test_a_checkpoint_taken_early_with_validation_changes_nothing_in_training(tmp_path):
    """max_minutes stops after the first step with a checkpoint and a validation an uninterrupted run never had."""
    from dataclasses import replace

    torch.set_num_threads(1)
    _another_process(0)
    whole = Trainer(_noisy_net(), CFG, tmp_path / "whole")
    whole.fit(_stream("random"), _noisy_loss, _validate)
    _another_process(0)
    early = Trainer(_noisy_net(), replace(CFG, max_minutes=0.0), tmp_path / "early")
    early.fit(_stream("random"), _noisy_loss, _validate)
    assert early.step == 1 and early.history[-1]["step"] == 1  # the checkpoint's row, for its validation
    _another_process(7)
    resumed = Trainer(_noisy_net(), CFG, tmp_path / "early")
    assert resumed.resume()
    resumed.fit(_stream("random"), _noisy_loss, _validate)
    _assert_identical(whole, resumed)


def test_a_checkpoint_of_an_older_version_resumes_with_a_warning(tmp_path, caplog):
    """Without the numpy/python states and the stream's position: the stream is replayed, torch's state restored."""
    import logging

    torch.set_num_threads(1)
    _another_process(0)
    whole = Trainer(_noisy_net(), CFG, tmp_path / "whole")
    whole.fit(_stream("planned"), _loss_with_dropout)
    _another_process(0)
    with pytest.raises(Killed):
        Trainer(_noisy_net(), CFG, tmp_path / "old").fit(_stream("planned", kill_after=5), _loss_with_dropout)
    path = tmp_path / "old/checkpoints/step-0000004/trainer_state.json"
    state = json.loads(path.read_text())
    path.write_text(json.dumps({k: v for k, v in state.items() if k not in ("rngs", "batches")}))
    _another_process(7)
    resumed = Trainer(_noisy_net(), CFG, tmp_path / "old")
    with caplog.at_level(logging.WARNING, logger="hwm.training.loop"):
        assert resumed.resume() and resumed.step == 4
    assert "older version" in caplog.text
    resumed.fit(_stream("planned"), _loss_with_dropout)
    _assert_identical(whole, resumed)  # this loss reads torch's generator only, which old checkpoints kept


def _loss_with_dropout(m, batch):
    idx, x = batch
    return (m(x) - Y[idx]).pow(2).mean(), {}


SIGINT_SCRIPT = """
import sys, time
import torch
from hwm.training.loop import TrainConfig, Trainer

X = torch.linspace(-1, 1, 48).reshape(16, 3)
Y = X @ torch.tensor([[1.0], [-2.0], [0.5]])

def main(run, pause):
    def batches():
        while True:
            yield X

    def loss(m, batch):
        time.sleep(pause)  # slow enough for the signal to land mid-run
        return (m(batch) - Y).pow(2).mean(), {}

    torch.manual_seed(0)
    cfg = TrainConfig(steps=30, lr=5e-2, warmup_steps=1, checkpoint_every=1000, log_every=1, ema_decay=0.9)
    trainer = Trainer(torch.nn.Linear(3, 1), cfg, run)
    trainer.resume()
    try:
        trainer.fit(batches(), loss)
    except KeyboardInterrupt:
        return 130
    return 0

if __name__ == "__main__":
    sys.exit(main(sys.argv[1], float(sys.argv[2])))
"""


def test_ctrl_c_saves_a_checkpoint_at_the_current_step_and_the_rerun_ends_with_the_same_weights(tmp_path):
    import importlib.util
    import os
    import signal
    import subprocess
    import sys
    import time

    from safetensors.torch import load_file

    script = tmp_path / "train_script.py"
    script.write_text(SIGINT_SCRIPT)
    cut = tmp_path / "cut"
    # Its own process group: the signal goes to the whole group, as a terminal's Ctrl-C does.
    proc = subprocess.Popen([sys.executable, str(script), str(cut), "0.2"], stderr=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, text=True, start_new_session=True)
    metrics = cut / "metrics.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and (
            not metrics.is_file() or len(metrics.read_text().splitlines()) < 3):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    (ckpt,) = (cut / "checkpoints").glob("step-*")  # checkpoint_every is 1000: this is the interrupt's
    step = int(ckpt.name.split("-")[1])
    assert 3 <= step < 30 and f"interrupted at step {step} of 30" in err and "run the same command again" in err
    # The rerun and an uninterrupted run, in this process (the same code; saves two interpreter starts).
    spec = importlib.util.spec_from_file_location("train_script", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main(cut, 0.0) == 0 and module.main(tmp_path / "whole", 0.0) == 0
    for name in ("model.safetensors", "ema.safetensors"):
        a = load_file(str(tmp_path / "whole/checkpoints/step-0000030" / name))
        b = load_file(str(cut / "checkpoints/step-0000030" / name))
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a), name
