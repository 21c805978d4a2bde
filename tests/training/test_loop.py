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
