import itertools

import torch

from hwm.training.loop import TrainConfig, Trainer, lr_at


def test_lr_scales_give_named_parameters_their_own_learning_rate_and_survive_a_resume(tmp_path):
    torch.manual_seed(0)
    model = torch.nn.ModuleDict({"body": torch.nn.Linear(3, 3), "head_new": torch.nn.Linear(3, 1)})
    cfg = TrainConfig(steps=4, lr=1e-2, warmup_steps=1, checkpoint_every=2, log_every=1)
    trainer = Trainer(model, cfg, tmp_path, lr_scales={"head_": 10.0})
    x = torch.randn(8, 3)

    def loss_fn(m, batch):
        return m["head_new"](m["body"](batch)).pow(2).mean(), {}

    trainer.fit(itertools.repeat(x), loss_fn)
    groups = trainer.optimizer.param_groups
    head = {id(p) for p in model["head_new"].parameters()}
    for g in groups:  # the last step's rate, times the group's scale
        want = lr_at(cfg.steps - 1, cfg) * (10.0 if all(id(p) in head for p in g["params"]) else 1.0)
        assert abs(g["lr"] - want) < 1e-12
    assert sorted(g["lr_scale"] for g in groups) == [1.0, 1.0, 10.0, 10.0]  # weights and biases of each
    again = Trainer(model, TrainConfig(steps=6, lr=1e-2, warmup_steps=1), tmp_path, lr_scales={"head_": 10.0})
    assert again.resume() and again.step == 4
    assert sorted(g["lr_scale"] for g in again.optimizer.param_groups) == [1.0, 1.0, 10.0, 10.0]
