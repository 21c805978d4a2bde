import json

import numpy as np
import pytest
import torch

from hwm.data.lerobot_format import CAMERAS, Episode, finalize, stage_episode
from hwm.errors import HwmError
from hwm.models.encoder import VisionEncoder
from hwm.models.encoder import preset as enc_preset
from hwm.models.encoder.features import cache_features
from hwm.models.io import CheckpointError
from hwm.models.vwm.configuration_vwm import preset
from hwm.models.vwm.data_vwm import SubtaskData
from hwm.models.vwm.modeling_vwm import VisualWorldModel

REST = "(on black_bowl_1 table) (on butter_1 table) (on butter_2 table) (on chocolate_pudding_1 table) (open drawer_1)"
HELD = "(grasped black_bowl_1) (on butter_1 table) (on butter_2 table) (on chocolate_pudding_1 table) (open drawer_1)"


def _episode(seed: int, n: int = 10) -> Episode:
    rng = np.random.default_rng(seed)
    ep = Episode("short/pick_bowl", "pick up the black bowl",
                 meta={"seed": 2_000_000 + seed, "task": "short/pick_bowl"})
    for t in range(n):
        sub = 0 if t < n // 2 else 1
        img = np.full((32, 32, 3), 40, dtype=np.uint8)
        img[4 + t: 10 + t, 4:10] = 220  # a moving square: subtasks look different
        held = t >= n // 2 - 1
        ep.add({"observation.state": rng.normal(size=5).astype(np.float32), "action": np.zeros(5, np.float32),
                "logic.state": ("(handempty) " + REST) if not held else HELD,
                "logic.action": "(pick black_bowl_1 table)" if sub == 0 else "(place black_bowl_1 table)",
                "logic.subtask_index": sub, "logic.keyframe": t in (n // 2 - 1, n - 1),
                "logic.subtask_done": t in (n // 2 - 1, n - 1),
                "logic.target_position": np.array([0.01 * t, 0.0, 0.1], np.float32)},
               {cam: img for cam in CAMERAS})
    return ep


@pytest.fixture(scope="module")
def micro_data(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("vwm")
    for i in range(3):
        stage_episode(tmp / "staging", i, _episode(i), fps=20)
    finalize(tmp / "ds", tmp / "staging", fps=20)
    enc = VisionEncoder(enc_preset("micro")).save(tmp / "enc")
    cache_features(tmp / "ds", enc, batch_size=8)
    return tmp


def _batch(model: VisualWorldModel, b: int = 8, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    cfg = model.cfg
    obs = torch.randn(b, 2, cfg.feature_tokens, cfg.feature_dim, generator=g)
    actions = ["(pick butter_1 table)" if i % 2 else "(place butter_1 table)" for i in range(b)]
    goal = obs[:, 0] + torch.tensor([1.0 if i % 2 else -1.0 for i in range(b)])[:, None, None]
    return {"obs": obs, "goal": goal, "q": torch.randn(b, 5, generator=g),
            "text_ids": model.encode_text(actions, ["(handempty)"] * b),
            "target": torch.randn(b, 3, generator=g) * 0.1}


def test_shapes_query_and_conditioning():
    model = VisualWorldModel(preset("micro")).eval()
    b = _batch(model, 4)
    kvs, valid = model.prefix(b["obs"], b["q"], b["text_ids"])
    assert len(kvs) == model.cfg.num_layers and valid.shape[0] == 4
    f = model.predict(b["obs"], b["q"], b["text_ids"], steps=3)
    assert f.shape == (4, 16, 32)
    one = model.query({c: b["obs"][0, i] for i, c in enumerate(model.cfg.obs_cameras)}, b["q"][0],
                      "(pick butter_1 table)", "(handempty)", steps=2)
    assert one.shape == (16, 32)
    other = model.query({c: b["obs"][0, i] for i, c in enumerate(model.cfg.obs_cameras)}, b["q"][0],
                        "(place butter_1 table)", "(handempty)", steps=2)
    assert not torch.allclose(one, other)  # the action text reaches the prediction expert
    with pytest.raises(ValueError, match="lacks camera"):
        model.query({}, b["q"][0], "(pick butter_1 table)", "(handempty)")


def _fit(model: VisualWorldModel, batch: dict, steps: int) -> list[tuple[torch.Tensor, dict]]:
    """AdamW steps on one batch; (loss, metrics) of each step."""
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    history = []
    for _ in range(steps):
        loss, m = model.loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        history.append((loss.detach(), m))
    return history


def test_denoiser_loss_falls_on_a_micro_dataset():
    torch.manual_seed(0)
    model = VisualWorldModel(preset("micro", predict_residual=True))
    batch = _batch(model, 8)
    history = _fit(model, batch, 60)
    losses, m = [float(loss) for loss, _ in history], history[-1][1]
    assert np.mean(losses[-10:]) < 0.6 * np.mean(losses[:5])
    assert {"flow", "swd", "ground_cm"} <= set(m)


def test_grounding_head_learns_where_the_named_target_is():
    torch.manual_seed(0)
    model = VisualWorldModel(preset("micro"))
    batch = _batch(model, 8)
    batch["target"] = torch.tensor([[0.1, 0.05, 0.0] if i % 2 else [-0.1, 0.0, 0.05] for i in range(8)])
    batch["target_px"] = torch.tensor([[0.6, -0.6] if i % 2 else [-0.3, 0.4] for i in range(8)])
    history = _fit(model, batch, 40)
    errors, m = [float(mm["ground_cm"]) for _, mm in history], history[-1][1]
    assert errors[-1] < 0.3 * errors[0], errors
    assert float(m["locate_acc"]) == 1.0  # the named target's token is found
    from hwm.models.vwm.modeling_vwm import target_cell

    cell, seen = target_cell(torch.tensor([[-0.99, -0.99], [0.99, 0.99], [0.1, -0.6], [1.5, 0.0]]), 4)
    assert cell.tolist()[:3] == [0, 15, 0 * 4 + 2] and seen.tolist() == [1, 1, 1, 0]
    without = VisualWorldModel(preset("micro", grounding_weight=0.0, target_hint=False))
    assert without.grounding_head is None and "ground_cm" not in without.loss(batch)[1]
    with pytest.raises(HwmError, match="target_hint needs the locate head"):
        preset("micro", grounding_weight=0.0)


def test_target_hint_reaches_the_prediction_expert():
    """The locate map is copied to the patches of each pooled cell, sums to 1, and changes the velocity."""
    torch.manual_seed(0)
    model = VisualWorldModel(preset("micro")).eval()  # 16 tokens (4x4), obs_pool 2 -> 2x2 cells
    logits = torch.tensor([[8.0, -8.0, -8.0, -8.0]])
    hint = model.target_hint(logits)
    assert hint.shape == (1, 16) and torch.allclose(hint.sum(-1), torch.tensor([4.0]), atol=1e-3)
    assert hint[0].reshape(4, 4)[:2, :2].min() > 0.99 and hint[0].reshape(4, 4)[2:].max() < 1e-3
    with torch.no_grad():
        model.hint_embed.fill_(1.0)
    batch = _batch(model, 2)
    kvs, valid = model.prefix(batch["obs"], batch["q"], batch["text_ids"])
    z = model.standardize(model._goal_obs(batch["obs"]))
    x, t = torch.randn_like(z), torch.full((2,), 0.5)
    other = model.target_hint(torch.tensor([[-8.0, -8.0, -8.0, 8.0]])).expand(2, -1)
    with torch.no_grad():
        v1 = model.velocity(x, t, z, kvs, valid, hint.expand(2, -1))
        v2 = model.velocity(x, t, z, kvs, valid, other)
    assert (v1 - v2).abs().max() > 1e-3
    with pytest.raises(ValueError, match="needs the target map"):
        model.velocity(x, t, z, kvs, valid)


def test_train_eval_pipeline_and_checkpoint_errors(micro_data, tmp_path, capsys):
    from hwm.evaluation.vwm import evaluate_vwm
    from hwm.models.state.configuration_state import preset as state_preset
    from hwm.models.vwm.pixel_vwm import pixel_preset, train_pixel
    from hwm.training.state import train_state
    from hwm.training.vwm import train_vwm

    ds = micro_data / "ds"
    data = SubtaskData(ds)
    assert len(data.items) == 6 and data.items[0].goal == 4 and data.items[1].first == 5
    assert data.items[0].state == HELD  # X_{m+1}: the state at the goal keyframe
    path = train_vwm(preset("micro", steps=4), ds, tmp_path / "vwm", checkpoint_every=4, val_dataset=ds)
    assert "retrieval top-1" in capsys.readouterr().out  # validation retrieval among each episode's subgoals
    pix = train_pixel(pixel_preset("micro", steps=2), ds, tmp_path / "pix", checkpoint_every=2)
    st = train_state(state_preset("micro", steps=4), [ds], tmp_path / "state", checkpoint_every=4)
    r = evaluate_vwm(path, ds, ds, tmp_path / "eval", pixel_model=pix, encoder_path=micro_data / "enc",
                     state_model=st, png_rows=2)
    assert set(r["rows"]) == {"vwm (latent)", "baseline: goal = current features",
                              "baseline: mean goal of the action type", "pixel-level variant"}
    assert r["held_out_eval_seeds"] is True and r["query_latency_ms"] > 0
    for row in r["rows"].values():
        assert 0 <= row["retrieval_top1"] <= 1 and np.isfinite(row["swd"])
    assert (tmp_path / "eval/vwm_subgoals.png").is_file()
    assert r["state_estimator"]["frames"] > 0
    with pytest.raises(CheckpointError, match="no visual world model"):
        VisualWorldModel.load(tmp_path / "missing")
    cfg = json.loads((path / "config.json").read_text())
    (path / "config.json").write_text(json.dumps({**cfg, "hidden_size": 48, "intermediate_size": 96}))
    with pytest.raises(CheckpointError, match="shape mismatch"):
        VisualWorldModel.load(path)


def test_two_datasets_train_as_one_mix(micro_data, tmp_path):
    import shutil

    from hwm.models.vwm.data_vwm import SubtaskMix
    from hwm.training.vwm import train_vwm

    ds = micro_data / "ds"
    twin = tmp_path / "twin"
    shutil.copytree(ds, twin)
    mix = SubtaskMix([SubtaskData(ds), SubtaskData(twin)])
    assert len(mix.items) == 12 and mix.num_episodes == 6
    path = train_vwm(preset("micro", steps=2), [ds, twin], tmp_path / "vwm", checkpoint_every=2)
    info = json.loads((tmp_path / "vwm/data_info.json").read_text())
    assert info["subtasks"] == 12 and VisualWorldModel.load(path) is not None
    meta_path = next((twin / "features/phi").glob("*.json"))
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({**meta, "encoder_sha256": "0" * 16}))
    with pytest.raises(HwmError, match="different encoders"):
        SubtaskMix([SubtaskData(ds), SubtaskData(twin)])
