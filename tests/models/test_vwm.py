import json

import numpy as np
import pytest
import torch

from hwm.configs import undocumented
from hwm.data.lerobot_format import CAMERAS, Episode, finalize, stage_episode
from hwm.errors import HwmError
from hwm.models.encoder import VisionEncoder
from hwm.models.encoder import preset as enc_preset
from hwm.models.encoder.features import cache_features
from hwm.models.io import CheckpointError
from hwm.models.vwm.configuration_vwm import CLASSES, config_parts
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


def _micro(**overrides) -> VisualWorldModel:
    """The micro vwm on 16 x 32 φ tokens (the micro encoder's)."""
    parts = config_parts("micro", **overrides)
    return VisualWorldModel(parts["model"], feature_dim=32, feature_tokens=16, training=parts["training"],
                            inference=parts["inference"])


def _batch(model: VisualWorldModel, b: int = 8, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(b, 2, model.feature_tokens, model.feature_dim, generator=g)
    actions = ["(pick butter_1 table)" if i % 2 else "(place butter_1 table)" for i in range(b)]
    goal = obs[:, 0] + torch.tensor([1.0 if i % 2 else -1.0 for i in range(b)])[:, None, None]
    return {"obs": obs, "goal": goal, "q": torch.randn(b, 5, generator=g),
            "text_ids": model.encode_text(actions, ["(handempty)"] * b),
            "target": torch.randn(b, 3, generator=g) * 0.1}


def test_shapes_query_and_conditioning():
    model = _micro().eval()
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
    model = _micro()
    batch = _batch(model, 8)
    history = _fit(model, batch, 60)
    losses, m = [float(loss) for loss, _ in history], history[-1][1]
    assert np.mean(losses[-10:]) < 0.6 * np.mean(losses[:5])
    assert {"flow", "swd", "ground_cm"} <= set(m)


def test_grounding_head_learns_where_the_named_target_is():
    torch.manual_seed(0)
    model = _micro()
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
    del batch["target"]
    with pytest.raises(ValueError, match="needs batch"):
        model.loss(batch)
    assert "ground_cm" not in _micro(grounding_weight=0.0).loss(batch)[1]


def test_target_hint_reaches_the_prediction_expert():
    """The locate map is copied to the patches of each pooled cell, sums to 1, and changes the velocity."""
    torch.manual_seed(0)
    model = _micro().eval()  # 16 tokens (4x4), obs_pool 2 -> 2x2 cells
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


def test_train_eval_pipeline_and_checkpoint_errors(micro_data, tmp_path, caplog):
    import logging

    from hwm.evaluation.vwm import evaluate_vwm
    from hwm.models.state.configuration_state import config_parts as state_parts
    from hwm.models.vwm.configuration_pixel import config_parts as pixel_parts
    from hwm.training.pixel_vwm import train_pixel
    from hwm.training.state import train_state
    from hwm.training.vwm import train_vwm

    caplog.set_level(logging.INFO)

    ds = micro_data / "ds"
    data = SubtaskData(ds)
    assert len(data.items) == 6 and data.items[0].goal == 4 and data.items[1].first == 5
    assert data.items[0].state == HELD  # X_{m+1}: the state at the goal keyframe
    parts = config_parts("micro", steps=4)
    path = train_vwm(parts["model"], parts["training"], ds, tmp_path / "vwm", checkpoint_every=4, val_dataset=ds,
                     inference=parts["inference"])
    assert "retrieval top-1" in caplog.text  # validation retrieval among each episode's subgoals
    saved = json.loads((path / "config.json").read_text())
    assert saved["derived"]["feature_tokens"] == 16 and saved["derived"]["feature_dim"] == 32
    assert saved["training"]["steps"] == 4 and saved["inference"]["flow_steps"] == 4
    pix = train_pixel(*pixel_parts("micro", steps=2).values(), ds, tmp_path / "pix", checkpoint_every=2)
    st = train_state(*state_parts("micro", steps=4).values(), [ds], tmp_path / "state", checkpoint_every=4)
    r = evaluate_vwm(path, ds, ds, tmp_path / "eval", pixel_model=pix, encoder_path=micro_data / "enc",
                     state_model=st, png_rows=2, spread_samples=3)
    conf = r["confidence"]  # the train data is the eval data here: every state is "seen"
    assert conf["samples"] == 3 and conf["spread_mean"] > 0
    assert list(conf["by_state"]) == ["state in the training data"] and conf["by_state"]["state in the training data"][
        "subtasks"] == 6
    assert "Subgoal confidence (3 flow samples" in (tmp_path / "eval/vwm_eval.md").read_text()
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
    cfg["model"] |= {"hidden_size": 48, "intermediate_size": 96}
    (path / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match="shape mismatch"):
        VisualWorldModel.load(path)


def test_auroc_ranks_the_positives_above_the_negatives():
    from hwm.evaluation.vwm import auroc

    scores = np.array([0.1, 0.4, 0.35, 0.8])
    assert auroc(scores, np.array([False, False, True, True])) == 0.75
    assert auroc(scores, np.array([False, False, False, True])) == 1.0
    assert auroc(np.ones(4), np.array([True, False, True, False])) == 0.5  # ties: no information
    assert auroc(scores, np.zeros(4, dtype=bool)) is None


def test_two_datasets_train_as_one_mix(micro_data, tmp_path):
    import shutil

    from hwm.models.vwm.data_vwm import SubtaskMix
    from hwm.training.vwm import train_vwm

    ds = micro_data / "ds"
    twin = tmp_path / "twin"
    shutil.copytree(ds, twin)
    mix = SubtaskMix([SubtaskData(ds), SubtaskData(twin)])
    assert len(mix.items) == 12 and mix.num_episodes == 6
    parts = config_parts("micro", steps=2)
    path = train_vwm(parts["model"], parts["training"], [ds, twin], tmp_path / "vwm", checkpoint_every=2)
    info = json.loads((tmp_path / "vwm/data_info.json").read_text())
    assert info["subtasks"] == 12 and VisualWorldModel.load(path) is not None
    meta_path = next((twin / "features/phi").glob("*.json"))
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({**meta, "encoder_sha256": "0" * 16}))
    with pytest.raises(HwmError, match="different encoders"):
        SubtaskMix([SubtaskData(ds), SubtaskData(twin)])


def test_every_config_field_is_documented():
    from hwm.models.vwm.configuration_pixel import CLASSES as PIXEL

    for cls in [*CLASSES.values(), *PIXEL.values()]:
        assert undocumented(cls) == [], cls.__name__
    import dataclasses

    assert [len(dataclasses.fields(cls)) for cls in CLASSES.values()] == [17, 12, 1]


def test_a_format_1_vwm_still_loads_and_one_trained_with_a_removed_option_is_refused(tmp_path):
    model = _micro().eval()
    model.save(tmp_path / "m")
    new = json.loads((tmp_path / "m/config.json").read_text())
    flat = {**new["model"], **new["training"], **new["inference"], **new["derived"], "type": "vwm",
            "format_version": 1, "predict_residual": True, "target_hint": True}
    (tmp_path / "m/config.json").write_text(json.dumps(flat))
    old = VisualWorldModel.load(tmp_path / "m")
    assert (old.feature_tokens, old.feature_dim, old.inference.flow_steps) == (16, 32, 4)
    b = _batch(model, 2)
    g = [torch.Generator().manual_seed(3) for _ in range(2)]
    assert torch.equal(model.predict(b["obs"], b["q"], b["text_ids"], generator=g[0]),
                       old.predict(b["obs"], b["q"], b["text_ids"], generator=g[1]))
    for bad in ({"predict_residual": False}, {"target_hint": None}):
        d = {**flat, **bad}
        d = {k: v for k, v in d.items() if v is not None}  # None: a model saved before the option existed
        (tmp_path / "m/config.json").write_text(json.dumps(d))
        with pytest.raises(CheckpointError, match="no longer has"):
            VisualWorldModel.load(tmp_path / "m")


def test_a_format_1_pixel_vwm_still_loads(tmp_path):
    from hwm.models.vwm.configuration_pixel import config_parts as pixel_parts
    from hwm.models.vwm.pixel_vwm import PixelSubgoalGenerator

    gen = PixelSubgoalGenerator(*pixel_parts("micro").values()).eval()
    gen.save(tmp_path / "p")
    new = json.loads((tmp_path / "p/config.json").read_text())
    flat = {**new["model"], **new["training"], "type": "vwm_pixel", "format_version": 1}
    (tmp_path / "p/config.json").write_text(json.dumps(flat))
    old = PixelSubgoalGenerator.load(tmp_path / "p")
    x, q = torch.rand(2, 3, 32, 32), torch.randn(2, 5)
    ids = gen.encode_text(["(pick butter_1 table)"] * 2, ["(handempty)"] * 2)
    with torch.no_grad():
        assert torch.equal(gen(x, q, ids), old(x, q, ids))
    assert old.training_cfg.steps == 30


def test_a_warm_start_copies_the_weights_and_statistics_and_refuses_another_config(tmp_path):
    from hwm.models.io import CheckpointError
    from hwm.training.vwm import warm_start

    torch.manual_seed(0)
    src = _micro().eval()
    src.set_stats(**{k: getattr(src, k) + 0.5 for k in ("feat_mean", "feat_std", "delta_std", "q_mean", "q_std")})
    src.save(tmp_path / "src")
    torch.manual_seed(1)
    new = _micro()
    assert not all(torch.equal(a, b) for a, b in zip(new.state_dict().values(), src.state_dict().values(), strict=True))
    warm_start(new, tmp_path / "src")
    mine, theirs = new.state_dict(), VisualWorldModel.load(tmp_path / "src").state_dict()
    assert mine.keys() == theirs.keys() and all(torch.equal(mine[k], theirs[k]) for k in mine)
    with pytest.raises(CheckpointError, match="another model config"):
        warm_start(_micro(num_layers=1), tmp_path / "src")
