"""Every trainer resumes bit-identically: a run stopped by Ctrl-C after k of N steps and run again ends with the
same tensors (weights, EMA, optimizer state) as a run of N steps that was never stopped (hwm/training/loop.py)."""

from __future__ import annotations

import random
import signal
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from hwm.data.lerobot_format import CAMERAS, Episode, finalize, stage_episode
from hwm.training.loop import Trainer

STEPS, STOP_AT, EVERY = 6, 3, 2  # a scheduled checkpoint (with validation) before the stop and after it

REST = "(on black_bowl_1 table) (on butter_1 table) (on butter_2 table) (on chocolate_pudding_1 table) (open drawer_1)"
HELD = "(grasped black_bowl_1) (on butter_1 table) (on butter_2 table) (on chocolate_pudding_1 table) (open drawer_1)"
ACTIONS = ["(pick black_bowl_1 table)", "(place black_bowl_1 table)"]


def _episode(seed: int, n: int = 10) -> Episode:
    """Two subtasks of a moving square, with actions, logical states, keyframes and target positions."""
    rng = np.random.default_rng(seed)
    ep = Episode("short/pick_bowl", "pick up the black bowl",
                 meta={"seed": 2_000_000 + seed, "task": "short/pick_bowl", "success": True})
    for t in range(n):
        sub = int(t >= n // 2)
        img = np.full((32, 32, 3), 40 + 20 * sub, dtype=np.uint8)
        img[4 + t: 10 + t, 4:10] = 220
        q = rng.normal(size=5).astype(np.float32)
        a = np.linspace(-0.8, 0.8, 5) * (1 - 2 * sub) + 0.05 * rng.normal(size=5)
        ep.add({"observation.state": q, "action": a.astype(np.float32),
                "logic.state": ("(handempty) " + REST) if t < n // 2 - 1 else HELD,
                "logic.action": ACTIONS[sub], "logic.subtask_index": sub,
                "logic.keyframe": t in (n // 2 - 1, n - 1), "logic.subtask_done": t in (n // 2 - 1, n - 1),
                "logic.target_position": q[:3] + np.array([0.2 * (1 - 2 * sub), 0.1, -0.1], np.float32)},
               {cam: img for cam in CAMERAS})
    return ep


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    """A 3-episode dataset with the φ features of a micro encoder, and CoT traces of 6 problems."""
    from hwm.data.traces import traces_for_plan, write_jsonl
    from hwm.models.encoder import VisionEncoder
    from hwm.models.encoder import preset as enc_preset
    from hwm.models.encoder.features import cache_features
    from hwm.tasks import random_problem

    torch.set_num_threads(1)
    tmp = tmp_path_factory.mktemp("resume")
    for i in range(3):
        stage_episode(tmp / "staging", i, _episode(i), fps=20)
    finalize(tmp / "ds", tmp / "staging", fps=20)
    torch.manual_seed(0)
    enc = VisionEncoder(enc_preset("micro")).save(tmp / "enc")
    cache_features(tmp / "ds", enc, batch_size=8)
    records = []
    for seed in range(9_000_400, 9_000_406):
        g = random_problem(seed, 2, 3)
        records += traces_for_plan(g.spec.problem(), g.solution.actions, random.Random(seed))
    write_jsonl(records, tmp / "traces" / "t.jsonl")
    return tmp


def _lwm(d: Path, out: Path) -> None:
    from hwm.models.lwm.configuration_lwm import config_parts
    from hwm.training.lwm import train_lwm

    p = config_parts("micro", steps=STEPS, batch_size=4)
    train_lwm(p["model"], p["training"], d / "traces", out, val_traces=d / "traces", checkpoint_every=EVERY)


def _encoder(d: Path, out: Path) -> None:
    from hwm.models.encoder.configuration_encoder import config_parts
    from hwm.training.encoder import train_encoder

    p = config_parts("micro", steps=STEPS, batch_size=4)
    train_encoder(p["model"], p["training"], [d / "ds"], out, checkpoint_every=EVERY, frame_stride=3)


def _state(d: Path, out: Path) -> None:
    from hwm.models.state.configuration_state import config_parts
    from hwm.training.state import train_state

    p = config_parts("micro", steps=STEPS)
    train_state(p["model"], p["training"], [d / "ds"], out, checkpoint_every=EVERY, val_dataset=d / "ds")


def _vwm(d: Path, out: Path) -> None:
    from hwm.models.vwm.configuration_vwm import config_parts
    from hwm.training.vwm import train_vwm

    p = config_parts("micro", steps=STEPS)
    train_vwm(p["model"], p["training"], d / "ds", out, val_dataset=d / "ds", checkpoint_every=EVERY,
              inference=p["inference"])


def _pixel(d: Path, out: Path) -> None:
    from hwm.models.vwm.configuration_pixel import config_parts
    from hwm.training.pixel_vwm import train_pixel

    p = config_parts("micro", steps=STEPS)
    train_pixel(p["model"], p["training"], d / "ds", out, checkpoint_every=EVERY)


def _vla(variant: str) -> Callable[[Path, Path], None]:
    def run(d: Path, out: Path) -> None:
        from hwm.models.vla.configuration_vla import config_parts
        from hwm.training.vla import train_vla

        # EMA, image shifts and colour jitter on: every source of randomness a policy trains with.
        p = config_parts("micro", variant=variant, steps=STEPS, ema_decay=0.9, shift_pixels=2, color_jitter=0.2)
        train_vla(p["model"], p["training"], d / "ds", out, val_dataset=d / "ds",
                  encoder_path=d / "enc" if variant == "hwm" else None, inference=p["inference"],
                  checkpoint_every=EVERY, cache_dir=d / "vla_cache")
    return run


TRAINERS = {"lwm": _lwm, "encoder": _encoder, "state": _state, "vwm": _vwm, "vwm-pixel": _pixel,
            "vla-hwm": _vla("hwm"), "vla-logic": _vla("logic")}


def _another_process(seed: int) -> None:
    """Global random states as another process (other stages run before, or none) would have them."""
    torch.manual_seed(seed)
    np.random.seed(seed)
    random.seed(seed)
    torch.randn(seed % 7 + 1)


def _final(run: Path) -> dict[str, torch.Tensor]:
    folder = run / "checkpoints" / f"step-{STEPS:07d}"
    out = {}
    for name in ("model", "ema", "optimizer"):
        if (folder / f"{name}.safetensors").is_file():
            out |= {f"{name}/{k}": v for k, v in load_file(str(folder / f"{name}.safetensors")).items()}
    return out


@pytest.mark.parametrize("component", list(TRAINERS))
def test_a_run_stopped_by_ctrl_c_and_run_again_ends_with_the_weights_of_an_uninterrupted_run(
        component, data, tmp_path, monkeypatch):
    train = TRAINERS[component]
    torch.set_num_threads(1)
    _another_process(1)
    train(data, tmp_path / "whole")

    step = Trainer._train_step

    def ctrl_c_after_k_steps(self, *args, **kwargs):
        out = step(self, *args, **kwargs)
        if self.step == STOP_AT:
            signal.raise_signal(signal.SIGINT)  # Ctrl-C: the trainer checkpoints this step and stops
        return out

    monkeypatch.setattr(Trainer, "_train_step", ctrl_c_after_k_steps)
    _another_process(3)
    with pytest.raises(KeyboardInterrupt):
        train(data, tmp_path / "cut")
    monkeypatch.setattr(Trainer, "_train_step", step)
    assert [p.name for p in sorted((tmp_path / "cut/checkpoints").glob("step-*"))][-1] == f"step-{STOP_AT:07d}"
    _another_process(2)  # the rerun: a new process with another history
    train(data, tmp_path / "cut")

    whole, resumed = _final(tmp_path / "whole"), _final(tmp_path / "cut")
    assert whole.keys() == resumed.keys() and any(k.startswith("model/") for k in whole)
    differ = sorted(k for k in whole if not torch.equal(whole[k], resumed[k]))
    assert not differ, f"{len(differ)} of {len(whole)} tensors differ, e.g. {differ[:4]}"
