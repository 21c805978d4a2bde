import itertools

import pytest
import torch

from hwm.training.loop import TrainConfig, Trainer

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
    # A session of its own: the signal goes to the process group, as a terminal's Ctrl-C does.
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
