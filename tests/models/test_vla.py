import json

import numpy as np
import pytest
import torch

from hwm.data.lerobot_format import CAMERAS, Episode, finalize, stage_episode
from hwm.errors import HwmError
from hwm.models.io import CheckpointError
from hwm.models.vla.configuration_vla import INFERENCE_PRESETS, TRAINING_PRESETS, VlaDerived, config_parts, preset
from hwm.models.vla.data_vla import BatchSampler
from hwm.models.vla.modeling_vla import GuidedVLA, block_ar, make_att_2d_masks
from hwm.models.vla.policy_vla import NORM_FILE, VlaPolicy, load_policy_parts, save_policy
from hwm.models.vla.text_vla import WordTokenizer, action_sentence, build_vocab, conditioning_text, suite_texts

VOCAB = build_vocab(suite_texts())
ACTIONS = ["(pick butter_1 table)", "(put-in butter_1 basket_1)"]


TRAIN, INFER = TRAINING_PRESETS["micro"], INFERENCE_PRESETS["micro"]
DERIVED = VlaDerived(vocab=VOCAB, goal_dim=24, goal_tokens=16)


def _cfg(variant="hwm", **kw):
    return preset("micro", variant=variant, **kw)


def _net(variant="hwm", **kw) -> GuidedVLA:
    """A micro network with the test vocabulary and a 16 x 24 goal."""
    return GuidedVLA(_cfg(variant, **kw), DERIVED)


def _save(folder, model, norm=None):
    return save_policy(folder, model, norm or _unit_normalizer(), TRAIN, INFER)


def _batch(cfg, b=3, seed=0, derived=DERIVED):
    g = torch.Generator().manual_seed(seed)
    ids, mask = WordTokenizer(derived.vocab, cfg.max_text_tokens)([ACTIONS[i % 2] for i in range(b)])
    return {"images": torch.rand(b, 2, 3, cfg.image_size, cfg.image_size, generator=g),
            "state": torch.randn(b, 5, generator=g), "text_ids": ids, "text_mask": mask,
            "goal_tokens": torch.randn(b, derived.goal_tokens, derived.goal_dim, generator=g),
            "actions": torch.randn(b, cfg.chunk_size, 5, generator=g),
            "action_is_pad": torch.zeros(b, cfg.chunk_size, dtype=torch.bool),
            "done": torch.tensor([0.0, 1.0, 0.0])[:b], "target": torch.randn(b, 3, generator=g)}


def test_mask_rule():
    ar = block_ar([3, 2, 2], [False, True, True], 1)
    m = make_att_2d_masks(torch.ones(1, 7, dtype=torch.bool), ar)[0]
    u, g, a = slice(0, 3), slice(3, 5), slice(5, 7)
    assert m[u, u].all() and not m[u, g].any() and not m[u, a].any()
    assert m[g, u].all() and m[g, g].all() and not m[g, a].any()
    assert m[a].all()


def test_mask_property_on_outputs():
    torch.manual_seed(0)
    model = _net().eval()
    cfg = model.cfg
    b = _batch(cfg)
    x, t = torch.randn(3, cfg.chunk_size, 5), torch.rand(3)
    with torch.no_grad():
        _, _, ref = model.forward_all(b, x, t)
        _, _, pert_act = model.forward_all(b, x + 5 * torch.randn_like(x), t * 0.3)
        b2 = dict(b, goal_tokens=b["goal_tokens"] + 5 * torch.randn_like(b["goal_tokens"]))
        _, _, pert_goal = model.forward_all(b2, x, t)
        b3 = dict(b, state=b["state"] + 1.0)
        _, _, pert_und = model.forward_all(b3, x, t)
    # perturbing goal or action tokens leaves the understanding outputs unchanged
    assert torch.allclose(ref[0], pert_act[0], atol=1e-5)
    assert torch.allclose(ref[0], pert_goal[0], atol=1e-5)
    # perturbing action tokens leaves the goal outputs unchanged
    assert torch.allclose(ref[1], pert_act[1], atol=1e-5)
    # ... while the other directions do flow
    assert not torch.allclose(ref[2], pert_goal[2], atol=1e-3)
    assert not torch.allclose(ref[1], pert_und[1], atol=1e-3)
    # text padding does not leak either: an extra padded text position changes nothing
    b4 = dict(b, text_ids=torch.cat([b["text_ids"], torch.full((3, 1), 7)], 1),
              text_mask=torch.cat([b["text_mask"], torch.zeros(3, 1, dtype=torch.bool)], 1))
    with torch.no_grad():
        _, _, padded = model.forward_all(b4, x, t)
    assert torch.allclose(ref[0], padded[0][:, :-1], atol=1e-5)
    assert torch.allclose(ref[2], padded[2], atol=1e-5)


@pytest.mark.parametrize("variant", ["unguided", "language", "logic", "hwm"])
def test_sampling_shapes_and_cache(variant):
    torch.manual_seed(0)
    model = _net(variant).eval()
    cfg = model.cfg
    assert (model.goal is not None) == (variant == "hwm")
    b = _batch(cfg)
    noise = torch.randn(3, cfg.chunk_size, 5)
    a1, l1 = model.sample_actions(b, noise=noise)
    a2, l2 = model.sample_actions(b, noise=noise, use_cache=False)
    assert a1.shape == (3, cfg.chunk_size, 5) and l1.shape == (3,)
    assert torch.allclose(a1, a2, atol=1e-4) and torch.allclose(l1, l2, atol=1e-5)
    assert torch.allclose(model.completion_logit(b), l1, atol=1e-5)


def test_hwm_variant_needs_goal():
    with pytest.raises(HwmError, match="goal_dim"):
        GuidedVLA(preset("micro"), VlaDerived(vocab=VOCAB))
    model = _net().eval()
    b = _batch(model.cfg)
    b.pop("goal_tokens")
    with pytest.raises(HwmError, match="goal_tokens"):
        model.sample_actions(b)


def test_texts():
    a = "(put-in butter_1 drawer_1)"
    assert conditioning_text("logic", a, "x") == a == conditioning_text("hwm", a, "x")
    assert conditioning_text("language", a, "x") == action_sentence(a) == "put the butter 1 in the drawer 1"
    assert conditioning_text("unguided", a, "put the butter in the drawer") == "put the butter in the drawer"
    ids, mask = WordTokenizer(VOCAB, 6)([a, "zzz"])
    assert mask.tolist() == [[True] * 3, [True, False, False]] and ids[1, 0] == 1  # unknown word
    ids, mask = WordTokenizer(VOCAB, 2)([a])
    assert mask.shape == (1, 2)  # truncated


# ----------------------------------------------------------------------------- micro dataset + training
def _episode(seed: int, target: bool = True, injected: tuple[int, ...] | None = None) -> Episode:
    """Two subtasks; the action and the target's offset from the gripper are set by the subtask
    (text/image), so the flow and grounding losses can fall."""
    rng = np.random.default_rng(seed)
    ep = Episode("short/butter_in_basket", "put the butter in the basket", meta={"seed": seed, "success": True})
    n = 16
    for t in range(n):
        sub = int(t >= n // 2)
        q = rng.normal(size=5).astype(np.float32)
        img = np.full((32, 32, 3), (40 * sub + 5 * t) % 255, dtype=np.uint8)
        a = np.linspace(-0.8, 0.8, 5) * (1 - 2 * sub) + 0.05 * rng.normal(size=5)
        row = {"observation.state": q, "action": a.astype(np.float32),
               "logic.state": "(handempty)", "logic.action": ACTIONS[sub], "logic.subtask_index": sub,
               "logic.keyframe": t in (n // 2 - 1, n - 1), "logic.subtask_done": t in (n // 2 - 2, n // 2 - 1, n - 1)}
        if target:
            row["logic.target_position"] = q[:3] + np.array([0.2 * (1 - 2 * sub), 0.1, -0.1], np.float32)
        if injected is not None:
            row["logic.injected"] = t in injected
        ep.add(row, {cam: img for cam in CAMERAS})
    return ep


@pytest.fixture(scope="module")
def micro_data(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("vla")
    for i in range(3):
        stage_episode(tmp / "staging", i, _episode(i), fps=20)
    finalize(tmp / "ds", tmp / "staging", fps=20)
    from hwm.models.encoder import VisionEncoder
    from hwm.models.encoder import preset as enc_preset

    VisionEncoder(enc_preset("micro")).save(tmp / "enc")
    return tmp


@pytest.fixture(scope="module")
def trained(micro_data):
    from hwm.training.vla import train_vla

    torch.manual_seed(0)
    parts = config_parts("micro", variant="hwm", steps=40, lr=3e-3, ema_decay=0.0, shift_pixels=1)
    path = train_vla(parts["model"], parts["training"], micro_data / "ds", micro_data / "run",
                     val_dataset=micro_data / "ds", encoder_path=micro_data / "enc", inference=parts["inference"],
                     checkpoint_every=20, cache_dir=micro_data / "cache")
    return micro_data, path


def test_loss_decreases_and_checkpoint(trained):
    tmp, path = trained
    from hwm.models.encoder import load_frozen_encoder
    from hwm.models.vla.data_vla import build_data, encode_goals
    from hwm.training.vla import validate

    rows = [json.loads(line) for line in (tmp / "run/metrics.jsonl").read_text().splitlines()]
    model, norm, _ = load_policy_parts(path)
    tr = model.training_cfg
    assert tr.steps == 40 and model.inference == INFER and model.derived.encoder_path == str(tmp / "enc")
    data = build_data(tmp / "ds", model.cfg, normalizer=norm, cache_dir=tmp / "cache")
    goals = encode_goals(data.goal_images, load_frozen_encoder(tmp / "enc"))
    torch.manual_seed(0)
    untrained = validate(GuidedVLA(model.cfg, model.derived), data, goals, tr)["val_flow"]
    after = validate(model, data, goals, tr)["val_flow"]
    assert after < 0.6 * untrained, (untrained, after)
    # The grounding head learned where the target is (offsets are 24 cm long; chance ~ their spread).
    ground0, ground1 = (validate(m, data, goals, tr)["val_ground_cm"]
                        for m in (GuidedVLA(model.cfg, model.derived), model))
    assert ground1 < 0.5 * ground0, (ground0, ground1)
    batch = next(iter(BatchSampler(data, model.cfg, tr, model.derived.vocab, goals, train=False)))
    assert model.locate_target(batch).shape == (8, 3)
    from hwm.training.vla import grounding_errors

    per = grounding_errors(model, data, tr, goals)
    assert set(per) == {"pick", "put-in"} and per["pick"]["n"] == 3
    assert (tmp / "run/curve.png").is_file()
    assert {"config.json", "model.safetensors", NORM_FILE} <= {p.name for p in path.iterdir()}
    assert any("val_done_f1" in r for r in rows)


def test_save_load_round_trip_and_serving(trained):
    tmp, path = trained
    from hwm.models.encoder import load_frozen_encoder

    a, b = VlaPolicy.load(path, seed=3), VlaPolicy.load(path, seed=3)
    enc = load_frozen_encoder(tmp / "enc")
    a.attach_encoder(enc)
    obs = {c: np.random.default_rng(0).integers(0, 255, (32, 32, 3), dtype=np.uint8) for c in CAMERAS}
    obs["observation.state"] = np.zeros(5, np.float32)
    goal = a.goal_from_image(obs[CAMERAS[0]])
    outs_a = [a.step(obs, ACTIONS[0], goal) for _ in range(3)]
    outs_b = [b.step(obs, ACTIONS[0], goal) for _ in range(3)]
    for x, y in zip(outs_a, outs_b, strict=True):
        assert np.allclose(x.action, y.action, atol=1e-5) and abs(x.done_prob - y.done_prob) < 1e-6
    assert [o.replanned for o in outs_a] == [True, False, True]  # n = 2 of k = 4
    assert outs_a[0].action.shape == (5,) and np.all(np.abs(outs_a[0].action) <= 1)
    assert 0 <= a.completion_prob(obs, ACTIONS[0], goal) <= 1
    # a new subtask text replans at once
    assert a.step(obs, ACTIONS[1], goal).replanned
    with pytest.raises(CheckpointError, match="goal_tokens"):
        a.step(obs, ACTIONS[0], None)


def test_clear_errors(trained, tmp_path):
    import shutil

    _, path = trained
    bad = tmp_path / "nostats"
    shutil.copytree(path, bad)
    (bad / NORM_FILE).unlink()
    with pytest.raises(CheckpointError, match="normalization"):
        VlaPolicy.load(bad)
    edited = tmp_path / "edited"
    shutil.copytree(path, edited)
    d = json.loads((edited / NORM_FILE).read_text())
    d["stats"]["action"]["q99"] = [2.0] * 5
    (edited / NORM_FILE).write_text(json.dumps(d))
    with pytest.raises(CheckpointError, match="differ"):
        VlaPolicy.load(edited)
    _, norm, _ = load_policy_parts(path)
    other = {k: dict(v) for k, v in norm.stats.items()}
    other["observation.state"]["mean"] = [9.0] * 5
    with pytest.raises(CheckpointError, match="observation.state"):
        VlaPolicy.load(path, expected_stats=other)
    wide = tmp_path / "wide"
    shutil.copytree(path, wide)
    c = json.loads((wide / "config.json").read_text())
    c["model"]["width_action"] = 48
    (wide / "config.json").write_text(json.dumps(c))
    with pytest.raises(CheckpointError, match="shape mismatch"):
        VlaPolicy.load(wide)
    c["model"]["variant"] = "nonsense"
    (wide / "config.json").write_text(json.dumps(c))
    with pytest.raises(HwmError, match="variant"):
        VlaPolicy.load(wide)
    c["model"]["goal_delta"] = True
    (wide / "config.json").write_text(json.dumps(c))
    with pytest.raises(CheckpointError, match="unknown model config field"):
        VlaPolicy.load(wide)


def test_grounding_needs_target_column(tmp_path):
    from hwm.models.vla.data_vla import build_data

    stage_episode(tmp_path / "staging", 0, _episode(0, target=False), fps=20)
    finalize(tmp_path / "ds", tmp_path / "staging", fps=20)
    with pytest.raises(HwmError, match="logic.target_position"):
        build_data(tmp_path / "ds", _cfg("logic"), cache_dir=None, need_target=True)
    data = build_data(tmp_path / "ds", _cfg("logic"), cache_dir=None)
    assert data.target is None


def test_a_libero_dataset_trains_with_its_own_sizes_and_cameras(tmp_path):
    """LIBERO's datasets: 8-D state, 7-D action, the community's camera names (read under the env's)."""
    from hwm.data.lerobot_format import COMMUNITY_CAMERAS
    from hwm.models.vla.data_vla import build_data

    ep = Episode("libero-loho/t1", "put the butter in the basket", meta={"seed": 0, "success": True})
    for t in range(8):
        sub = int(t >= 4)
        ep.add({"observation.state": np.full(8, 0.1 * t, np.float32), "action": np.full(7, 0.5 - sub, np.float32),
                "logic.state": "(handempty)", "logic.action": ACTIONS[sub], "logic.subtask_index": sub,
                "logic.keyframe": t in (3, 7), "logic.subtask_done": t in (3, 7)},
               {key: np.full((32, 32, 3), 30 * t, np.uint8) for key in COMMUNITY_CAMERAS})
    stage_episode(tmp_path / "staging", 0, ep, fps=20)
    finalize(tmp_path / "ds", tmp_path / "staging", fps=20)
    with pytest.raises(HwmError, match=r"action is 7-D, the model.s action_dim is 5: train with --set action_dim=7"):
        build_data(tmp_path / "ds", _cfg("logic", state_dim=8), cache_dir=None)
    with pytest.raises(HwmError, match=r"observation.state is 8-D.*--set state_dim=8"):
        build_data(tmp_path / "ds", _cfg("logic"), cache_dir=None)
    data = build_data(tmp_path / "ds", _cfg("logic", state_dim=8, action_dim=7), cache_dir=None)
    assert data.action.shape[1:] == (7,) and data.state.shape[1:] == (8,)
    from hwm.data.lerobot_format import DatasetReader
    from hwm.models.common.data_fit import check_fit

    with pytest.raises(HwmError, match=r"LIBERO tasks \(libero-loho/t1\).*--set symbols=libero"):
        check_fit(DatasetReader(tmp_path / "ds"), state_dim=8, symbols="builtin")  # what the state and vwm check
    check_fit(DatasetReader(tmp_path / "ds"), state_dim=8, symbols="libero")


def test_resume_with_other_config_fails(trained):
    from hwm.training.vla import train_vla

    tmp, _ = trained
    parts = config_parts("micro", variant="hwm", steps=40, lr=1e-2, ema_decay=0.0, shift_pixels=1)
    with pytest.raises(CheckpointError, match="training.lr"):
        train_vla(parts["model"], parts["training"], tmp / "ds", tmp / "run", encoder_path=tmp / "enc",
                  inference=parts["inference"], cache_dir=tmp / "cache")


def test_save_policy_roundtrip_logic(tmp_path):

    torch.manual_seed(0)
    model = _net("logic").eval()
    norm = _unit_normalizer()
    _save(tmp_path / "p", model, norm)
    again, norm2, _ = load_policy_parts(tmp_path / "p")
    assert again.derived == model.derived and again.inference == INFER and again.training_cfg == TRAIN
    b = _batch(model.cfg)
    noise = torch.randn(3, model.cfg.chunk_size, 5)
    assert torch.allclose(model.sample_actions(b, noise=noise)[0], again.sample_actions(b, noise=noise)[0])
    assert norm2.fingerprint() == norm.fingerprint()


def _unit_normalizer():
    """Identity statistics for 5-d states and actions (the micro policies' saved normalizer)."""
    from hwm.data.normalize import Normalizer

    return Normalizer({"observation.state": {"mean": [0.0] * 5, "std": [1.0] * 5},
                       "action": {"q01": [-1.0] * 5, "q99": [1.0] * 5}},
                      {"observation.state": "mean_std", "action": "quantile"})


def _eval_worker_with_untrained_policy(tmp_path) -> None:
    """This process becomes an `hwm eval vla` worker holding a saved, untrained micro logic policy."""
    from hwm.evaluation import vla as eval_vla

    torch.manual_seed(0)
    _save(tmp_path / "p", _net("logic").eval())
    eval_vla._init_worker(str(tmp_path / "p"), None, 1)


def test_eval_rollout_one_subtask(tmp_path):
    """The eval harness end to end on one layout: expert prefix, snapshot, true goal, restore, policy."""
    from hwm.evaluation import vla as eval_vla

    _eval_worker_with_untrained_policy(tmp_path)
    job = eval_vla.Job("place wooden_tray_1", "short/butter_on_tray", 1, 9_000_001, max_steps=6,
                       video=str(tmp_path / "v.mp4"))
    r = eval_vla.run_job(job)
    assert "skipped" not in r, r
    assert r["steps"] == 6 and len(r["preds"]) == 6 and r["expert_steps"] > 10
    assert r["success"] is False and (tmp_path / "v.mp4").is_file()
    s = eval_vla.summarize([r])
    assert s["per_primitive"]["place wooden_tray_1"]["n"] == 1


def test_eval_job_result_does_not_depend_on_the_jobs_run_before(tmp_path):
    """One worker runs many jobs with one policy: a job's rollout must depend on its own seed only."""
    from hwm.evaluation import vla as eval_vla

    _eval_worker_with_untrained_policy(tmp_path)
    job = eval_vla.Job("place wooden_tray_1", "short/butter_on_tray", 1, 9_000_001, max_steps=8)
    other = eval_vla.Job("place wooden_tray_1", "short/butter_on_tray", 1, 9_000_002, max_steps=8)
    alone = eval_vla.run_job(job)["end_state"]
    eval_vla.run_job(other)
    after_another = eval_vla.run_job(job)["end_state"]
    assert after_another == alone


def test_warm_start_from_logic(tmp_path):
    from hwm.training.vla import warm_start

    torch.manual_seed(0)
    logic = _net("logic")
    _save(tmp_path / "logic", logic)
    hwm = _net("hwm")
    n = warm_start(hwm, tmp_path / "logic")
    assert n == len(logic.state_dict())
    assert torch.equal(hwm.action.layers[0].mlp.up_proj.weight, logic.action.layers[0].mlp.up_proj.weight)


def test_warm_start_merges_the_goal_expert_of_one_policy_with_the_rest_of_another(tmp_path):
    from hwm.training.vla import warm_start

    torch.manual_seed(0)
    old_hwm = _net("hwm")
    _save(tmp_path / "hwm", old_hwm)
    torch.manual_seed(1)
    new_logic = _net("logic")
    _save(tmp_path / "logic", new_logic)
    torch.manual_seed(2)
    merged = _net("hwm")
    n = warm_start(merged, f"{tmp_path / 'hwm'}+{tmp_path / 'logic'}")
    assert n == len(merged.state_dict())
    goal = [k for k in merged.state_dict() if k.startswith("goal")]
    assert goal and all(torch.equal(merged.state_dict()[k], old_hwm.state_dict()[k]) for k in goal)
    assert torch.equal(merged.action.layers[0].mlp.up_proj.weight, new_logic.action.layers[0].mlp.up_proj.weight)
    with pytest.raises(CheckpointError, match="empty folder"):
        warm_start(merged, f"{tmp_path / 'hwm'}+")


def test_augment_reports_how_far_the_content_moved():
    from hwm.models.vla.data_vla import augment

    s = _cfg("logic").image_size
    img = torch.zeros(4, 2, 3, s, s)
    img[:, :, :, 10, 20] = 1.0  # one bright pixel at x = 20, y = 10
    out, moved = augment(img, [3, 3], 0.0, torch.Generator().manual_seed(0))
    for b in range(4):
        for c in range(2):
            y, x = np.unravel_index(int(out[b, c, 0].argmax()), (s, s))
            assert np.allclose([(x - 20) * 2 / s, (y - 10) * 2 / s], moved[b, c].numpy())
    assert moved.abs().max() > 0


def test_a_camera_with_shift_zero_is_never_moved():
    from hwm.models.vla.data_vla import augment

    cfg = _cfg("logic")
    shifts = config_parts("micro", shift_pixels=[3, 0])["training"].camera_shifts(cfg.cameras)
    assert shifts == [3, 0]
    img = torch.rand(8, 2, 3, cfg.image_size, cfg.image_size)
    out, moved = augment(img, shifts, 0.0, torch.Generator().manual_seed(0))
    assert torch.equal(out[:, 1], img[:, 1]) and not moved[:, 1].any()
    assert moved[:, 0].abs().max() > 0 and not torch.equal(out[:, 0], img[:, 0])
    with pytest.raises(HwmError, match="3 values for 2 cameras"):
        config_parts("micro", shift_pixels=[1, 2, 3])["training"].camera_shifts(cfg.cameras)
    with pytest.raises(HwmError, match="shift_pixels must be >= 0"):
        config_parts("micro", shift_pixels=[-1, 0])


def test_heatmap_target_is_a_distribution_whose_mean_is_the_position():
    from hwm.models.vla.modeling_vla import heatmap_target

    side = 8
    px = torch.tensor([[0.13, -0.4], [-0.8, 0.85], [0.0, 0.0]])
    w = heatmap_target(px, side)
    assert torch.allclose(w.sum(-1), torch.ones(3))
    centres = -1 + (2 * torch.arange(side) + 1) / side
    ys, xs = torch.meshgrid(centres, centres, indexing="ij")
    mean = torch.stack([(w * xs.flatten()).sum(-1), (w * ys.flatten()).sum(-1)], -1)
    assert torch.allclose(mean, px, atol=1e-5)
    corner = heatmap_target(torch.tensor([[-0.99, -0.99]]), side)  # beyond the last centre: clamped
    assert corner[0, 0] == 1.0


def test_primitive_weights_shift_the_sampling_mass(micro_data):
    from hwm.models.vla.data_vla import build_data, primitive_type

    data = build_data(micro_data / "ds", _cfg("logic"), cache_dir=None)
    types = np.array([primitive_type(a) for a in data.logic_action])
    first, second = sorted(set(types))
    balanced = data.sample_weights(True)
    boosted = data.sample_weights(True, {first: 3.0})

    def mass(w, t):
        return float(w[types == t].sum())

    assert mass(balanced, first) + mass(balanced, second) == pytest.approx(1.0)
    # 3x the mass of `first` relative to `second`, the same frames within each type.
    ratio = mass(balanced, first) / mass(balanced, second)
    assert mass(boosted, first) / mass(boosted, second) == pytest.approx(3 * ratio)
    with pytest.raises(HwmError, match="not in the data"):
        data.sample_weights(True, {"pick nowhere": 2.0})
    with pytest.raises(HwmError, match="positive"):
        config_parts("micro", primitive_weights={first: 0.0})


def test_long_segments_are_never_sampled(micro_data):
    from hwm.models.vla.data_vla import build_data

    data = build_data(micro_data / "ds", _cfg("logic"), cache_dir=None)  # segments of 8 frames
    assert np.allclose(data.sample_weights(True, max_segment_frames=8), data.sample_weights(True))
    with pytest.raises(HwmError, match="longer than max_segment_frames"):
        data.sample_weights(True, max_segment_frames=7)
    first = data.goal_index == data.goal_index[0]
    data.goal_index[data.episode == data.episode[0]] = data.goal_index[0]  # episode 0: one 16-frame segment
    w = data.sample_weights(True, max_segment_frames=8)
    assert first.sum() == 8 and w[data.episode == data.episode[0]].sum() == 0 and w.sum() == pytest.approx(1.0)
    with pytest.raises(HwmError, match="max_segment_frames must be"):
        config_parts("micro", max_segment_frames=0)


def test_frames_of_a_deliberate_mistake_can_be_left_out(tmp_path):
    from hwm.models.vla.data_vla import build_data, concat_data

    for i in range(2):
        stage_episode(tmp_path / "staging", i, _episode(i, injected=(2, 3, 4)), fps=20)
    finalize(tmp_path / "ds", tmp_path / "staging", fps=20)
    data = build_data(tmp_path / "ds", _cfg("logic"), cache_dir=None, lead_in_frames=5)
    assert data.injected is not None and np.flatnonzero(data.injected).tolist() == [2, 3, 4, 18, 19, 20]
    kept = data.sample_weights(True, skip_injected=True)
    assert (kept[data.injected[data.frames_of(np.arange(len(data)))]] == 0).all() and kept.sum() == pytest.approx(1)
    assert (data.sample_weights(True) > 0).all()  # off by default: the old behaviour
    both = concat_data([data, data])
    assert both.injected.sum() == 12 and len(both.injected) == 2 * data.n_frames
    fixing = data.correction_mask(3)  # the 3 frames after each mistake, in its own episode
    assert np.flatnonzero(fixing).tolist() == [5, 6, 7, 21, 22, 23]
    base = data.sample_weights(True, skip_injected=True)
    more = data.sample_weights(True, skip_injected=True, correction_weight=4.0, correction_frames=3)
    rows = fixing[data.frames_of(np.arange(len(data)))]
    ratio = more[rows] / base[rows] / (more[~rows & (base > 0)] / base[~rows & (base > 0)]).mean()
    np.testing.assert_allclose(ratio, 4.0, rtol=1e-6)  # those frames are drawn 4x as often as the rest, relatively


def test_stacked_datasets_read_their_frames_from_the_parts_without_copying_them(tmp_path):
    from hwm.models.vla.data_vla import FrameStack

    rng = np.random.default_rng(0)
    parts = [rng.integers(0, 255, (n, 2, 3, 4, 4), dtype=np.uint8) for n in (5, 1, 7)]
    np.save(tmp_path / "part.npy", parts[2])
    parts[2] = np.load(tmp_path / "part.npy", mmap_mode="r")  # a cache stays on disk
    stack = FrameStack([FrameStack(parts[:2]), parts[2]])
    whole = np.concatenate(parts)
    assert len(stack) == 13 and stack.shape == whole.shape and len(stack.parts) == 3
    rows = rng.integers(-13, 13, (4, 6))
    assert np.array_equal(stack[rows], whole[rows]) and np.array_equal(stack[3:9], whole[3:9])
    assert np.array_equal(stack[np.int64(12)], whole[12])
    with pytest.raises(IndexError, match="13 frames"):
        stack[np.array([13])]
    with pytest.raises(HwmError, match="same frame shape"):
        FrameStack([parts[0], np.zeros((2, 1, 3, 4, 4), np.uint8)])


def test_lead_in_rows_start_a_subtask_from_the_previous_ones_retreat(micro_data):
    """A segment also starts from the previous subtask's frames after its effect (its retreat), with the
    next subtask's text, target and segment end: the runtime hands over partway through that retreat."""
    from hwm.data.lerobot_format import DatasetReader
    from hwm.models.vla.data_vla import build_data, concat_data

    cfg = _cfg("logic")
    data = build_data(micro_data / "ds", cfg, cache_dir=micro_data / "cache", lead_in_frames=5)
    plain = build_data(micro_data / "ds", cfg, cache_dir=micro_data / "cache")
    assert data.n_frames == plain.n_frames == len(plain) == 48
    assert len(data) == 48 + 3 * 2  # the two done frames (6, 7) of each episode's first subtask
    rows = np.arange(48, 54)
    assert data.frames_of(rows).tolist() == [6, 7, 22, 23, 38, 39]
    assert {data.text[r] for r in rows} == {ACTIONS[1]} and not data.done[rows].any()
    assert data.seg_end[rows].tolist() == [16, 16, 32, 32, 48, 48]
    b = BatchSampler(data, cfg, TRAIN, VOCAB, train=False).batch(rows[:1])
    k = cfg.chunk_size
    assert torch.equal(b["actions"][0], torch.from_numpy(data.action[6:6 + k]))  # the recorded retreat
    assert torch.equal(b["state"][0], torch.from_numpy(data.state[6]))
    reader = DatasetReader(micro_data / "ds")
    world = np.asarray(reader.column(0, "logic.target_position"), np.float32)
    q = np.asarray(reader.column(0, "observation.state"), np.float32)
    assert np.allclose(data.target[48], (world[8] - q[6, :3]) / cfg.grounding_scale, atol=1e-6)
    both = concat_data([data, data])
    assert len(both) == 108 and both.frames_of(np.array([54 + 48])).tolist() == [48 + 6]
    assert BatchSampler(both, cfg, TRAIN, VOCAB).batch(np.arange(100, 108))["actions"].shape == (8, k, 5)


def test_the_policy_tracks_the_envs_command_from_its_own_actions(tmp_path):
    import gymnasium as gym

    import hwm.sim  # noqa: F401
    from hwm.models.vla.policy_vla import VlaPolicy

    torch.manual_seed(0)
    cfg = _cfg("logic", command_input=True)
    assert cfg.state_input_dim == cfg.state_dim + 4
    _save(tmp_path / "p", GuidedVLA(cfg, DERIVED).eval())
    policy = VlaPolicy.load(tmp_path / "p")
    env = gym.make("hwm/Tabletop-v0", task="short/pick_tomato_sauce", image_size=32)
    obs, _ = env.reset(seed=9_000_001)
    policy.reset(seed=0)
    for _ in range(8):
        out = policy.step(obs, "(pick tomato_sauce_1 table)")
        obs, *_ = env.step(out.action)
        np.testing.assert_allclose(policy._command, env.unwrapped.target[:4], atol=1e-5)
    lead = policy._batch(obs, "(pick tomato_sauce_1 table)", None)["state"][0, 5:]
    assert lead.abs().max() > 0  # the untrained policy moved, and the command ran ahead of the gripper
    env.close()


def test_a_widened_state_input_starts_from_the_source_policy(tmp_path):
    from hwm.training.vla import warm_start

    torch.manual_seed(0)
    src = _net("logic").eval()
    _save(tmp_path / "p", src)
    new = _net("logic", command_input=True)
    warm_start(new, tmp_path / "p")
    w = new.state_proj.weight.detach()
    assert torch.equal(w[:, :5], src.state_proj.weight) and not w[:, 5:].any()


def test_training_rows_carry_the_replayed_command_lead(micro_data):
    from hwm.models.vla.data_vla import build_data

    cfg = preset("micro", variant="logic", command_input=True)
    d = build_data(micro_data / "ds", cfg, cache_dir=micro_data / "cache")
    assert d.state.shape[1] == cfg.state_input_dim and np.isfinite(d.state).all()


def test_eval_overrides_only_inference_settings(tmp_path):
    from hwm.evaluation import vla as eval_vla

    torch.manual_seed(0)
    _save(tmp_path / "p", _net("logic").eval())
    eval_vla._init_worker(str(tmp_path / "p"), None, 1, overrides={"n_action_steps": 1})
    assert eval_vla._POLICY.inference.n_action_steps == 1
    job = eval_vla.Job("place wooden_tray_1", "short/butter_on_tray", 1, 9_000_001, max_steps=3)
    assert eval_vla.run_job(job)["steps"] == 3
    with pytest.raises(CheckpointError, match="not inference settings"):
        eval_vla._init_worker(str(tmp_path / "p"), None, 1, overrides={"chunk_size": 2})
    with pytest.raises(HwmError, match="takes int"):
        eval_vla._init_worker(str(tmp_path / "p"), None, 1, overrides={"n_action_steps": "two"})
    with pytest.raises(HwmError, match="n_action_steps must be in"):
        VlaPolicy.load(tmp_path / "p", overrides={"n_action_steps": 99})  # more than the chunk


def test_every_config_field_is_documented_and_the_parts_do_not_share_names():
    from hwm.configs import describe, undocumented
    from hwm.models.vla.configuration_vla import PART_CLASSES, VlaDerived

    for cls in (*PART_CLASSES.values(), VlaDerived):
        assert undocumented(cls) == [], cls
    parts = config_parts("tiny")
    assert len(parts["model"].__dataclass_fields__) <= 35
    rows = describe(parts["inference"])
    assert rows[0][:3] == ("n_action_steps", "int", "5") and rows[0][3].startswith("Actions executed")
    with pytest.raises(HwmError, match="did you mean n_action_steps"):
        config_parts("tiny", n_action_step=2)
    with pytest.raises(HwmError, match="takes bool"):
        config_parts("tiny", film_text="maybe")


def test_a_format_1_policy_folder_still_loads_and_one_with_a_removed_option_is_refused(tmp_path):
    """Format 1 kept every field in one flat VlaConfig, derived values included."""
    import dataclasses

    torch.manual_seed(0)
    model = _net("logic").eval()
    folder = _save(tmp_path / "p", model)
    flat = {"type": "vla", "format_version": 1, **dataclasses.asdict(model.cfg), **dataclasses.asdict(TRAIN),
            **dataclasses.asdict(INFER), **dataclasses.asdict(model.derived), "goal_delta": False,
            "action_samples": 1}
    (folder / "config.json").write_text(json.dumps(flat))
    again, _, _ = load_policy_parts(folder)
    b = _batch(model.cfg)
    noise = torch.randn(3, model.cfg.chunk_size, 5)
    assert torch.equal(model.sample_actions(b, noise=noise)[0], again.sample_actions(b, noise=noise)[0])
    (folder / "config.json").write_text(json.dumps({**flat, "action_samples": 4}))
    with pytest.raises(CheckpointError, match="action_samples=4, an option this hwm no longer has"):
        load_policy_parts(folder)


def test_the_compiled_inference_path_gives_the_same_actions_up_to_rounding():
    """Traced by dynamo as in the runtime; "aot_eager" instead of inductor keeps the test to seconds (inductor's
    kernels: `python benchmarks/run.py vla`)."""
    torch.manual_seed(0)
    model = _net("hwm").prepare_inference()
    b, noise = _batch(model.cfg), torch.randn(3, model.cfg.chunk_size, 5)
    eager, head = model.sample_actions(b, noise=noise, steps=3), model.completion_logit(b)
    model.compile_inference(backend="aot_eager")
    compiled = model.sample_actions(b, noise=noise, steps=3)
    assert model._compiled is not None
    assert torch.allclose(eager[0], compiled[0], atol=1e-4) and torch.allclose(eager[1], compiled[1], atol=1e-4)
    assert torch.allclose(head, model.completion_logit(b), atol=1e-4)
    model.train()
    assert model._compiled is None and model._fused is None


def test_compile_without_a_cpp_compiler_is_one_clear_error(monkeypatch):
    import shutil

    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(HwmError, match="compile=true needs a C\\+\\+ compiler"):
        _net("logic").compile_inference()


def test_a_compiling_policy_pads_its_text_to_one_length():
    ids, mask = WordTokenizer(VOCAB, 12)([ACTIONS[0]], multiple_of=8)
    assert ids.shape == mask.shape == (1, 8) and 0 < int(mask.sum()) < 8
    assert WordTokenizer(VOCAB, 6)([ACTIONS[0]], multiple_of=8)[0].shape == (1, 6)  # never past max_tokens


def _two_datasets(tmp_path) -> None:
    from hwm.data.lerobot_format import finalize, stage_episode

    for name, n in (("a", 2), ("b", 3)):
        for i in range(n):
            stage_episode(tmp_path / name / "staging", i, _episode(i), fps=20)
        finalize(tmp_path / name / "ds", tmp_path / name / "staging", fps=20)


def test_training_data_from_two_datasets_keeps_segments_apart(tmp_path):
    from hwm.models.vla.data_vla import build_data, build_datasets

    _two_datasets(tmp_path)
    cfg = _cfg("logic")
    a = build_data(tmp_path / "a" / "ds", cfg, cache_dir=tmp_path / "cache")
    both = build_datasets([tmp_path / "a" / "ds", tmp_path / "b" / "ds"], cfg, cache_dir=tmp_path / "cache")
    assert len(both) == len(a) + len(build_data(tmp_path / "b" / "ds", cfg, cache_dir=tmp_path / "cache"))
    n = len(a)
    assert (both.seg_end[:n] <= n).all() and (both.seg_end[n:] > n).all()  # chunks never cross datasets
    assert len(set(both.episode[:n].tolist()) & set(both.episode[n:].tolist())) == 0
    assert both.normalizer.fingerprint() == a.normalizer.fingerprint()  # the first dataset's statistics
    np.testing.assert_array_equal(both.state[:n], a.state)


def test_the_fused_inference_path_gives_the_same_actions_and_is_dropped_for_training():
    torch.manual_seed(0)
    model = _net("hwm").eval()
    b, noise = _batch(model.cfg), torch.randn(3, model.cfg.chunk_size, 5)
    plain = model.sample_actions(b, noise=noise, steps=4)
    head = model.completion_logit(b)
    model.prepare_inference()
    fused = model.sample_actions(b, noise=noise, steps=4)
    assert model._fused is not None
    assert torch.allclose(plain[0], fused[0], atol=1e-6) and torch.allclose(plain[1], fused[1], atol=1e-6)
    assert torch.allclose(head, model.completion_logit(b), atol=1e-6)
    model.train()
    assert model._fused is None  # training changes the weights: the fused copies would go stale
