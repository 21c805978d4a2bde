import json

import numpy as np
import pytest
import torch

from hwm.data.lerobot_format import CAMERAS, Episode, finalize, stage_episode
from hwm.errors import HwmError
from hwm.models.io import CheckpointError
from hwm.models.vla.configuration_vla import preset
from hwm.models.vla.data_vla import BatchSampler
from hwm.models.vla.modeling_vla import GuidedVLA, block_ar, make_att_2d_masks
from hwm.models.vla.policy_vla import NORM_FILE, VlaPolicy, load_policy_parts, save_policy
from hwm.models.vla.text_vla import WordTokenizer, action_sentence, build_vocab, conditioning_text, suite_texts

VOCAB = build_vocab(suite_texts())
ACTIONS = ["(pick butter_1 table)", "(put-in butter_1 basket_1)"]


def _cfg(variant="hwm", **kw):
    return preset("micro", variant=variant, vocab=VOCAB, goal_dim=24, goal_tokens=16, **kw)


def _batch(cfg, b=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    ids, mask = WordTokenizer(cfg.vocab, cfg.max_text_tokens)([ACTIONS[i % 2] for i in range(b)])
    return {"images": torch.rand(b, 2, 3, cfg.image_size, cfg.image_size, generator=g),
            "state": torch.randn(b, 5, generator=g), "text_ids": ids, "text_mask": mask,
            "goal_tokens": torch.randn(b, cfg.goal_tokens, cfg.goal_dim, generator=g),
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
    cfg = _cfg()
    model = GuidedVLA(cfg).eval()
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
    cfg = _cfg(variant)
    model = GuidedVLA(cfg).eval()
    assert (model.goal is not None) == (variant == "hwm")
    b = _batch(cfg)
    noise = torch.randn(3, cfg.chunk_size, 5)
    a1, l1 = model.sample_actions(b, noise=noise)
    a2, l2 = model.sample_actions(b, noise=noise, use_cache=False)
    assert a1.shape == (3, cfg.chunk_size, 5) and l1.shape == (3,)
    assert torch.allclose(a1, a2, atol=1e-4) and torch.allclose(l1, l2, atol=1e-5)
    assert torch.allclose(model.completion_logit(b), l1, atol=1e-5)


def test_several_action_samples_give_the_mean_of_the_single_draws():
    torch.manual_seed(0)
    cfg = _cfg("hwm")
    model = GuidedVLA(cfg).eval()
    b = _batch(cfg)  # 3 rows
    noise = torch.randn(3 * 4, cfg.chunk_size, 5)  # row-major: 4 draws for row 0, then row 1, ...
    mean, logit = model.sample_actions(b, noise=noise, samples=4)
    assert mean.shape == (3, cfg.chunk_size, 5) and logit.shape == (3,)
    singles = torch.stack([model.sample_actions(b, noise=noise[j::4])[0] for j in range(4)], 1)  # [3, 4, k, A]
    assert torch.allclose(mean, singles.mean(1), atol=1e-5)
    assert not torch.allclose(mean, singles[:, 0], atol=1e-3)  # a real average, not one draw
    uncached, logit2 = model.sample_actions(b, noise=noise, samples=4, use_cache=False)
    assert torch.allclose(mean, uncached, atol=1e-4) and torch.allclose(logit, logit2, atol=1e-5)
    with pytest.raises(HwmError, match="noise must be"):
        model.sample_actions(b, noise=noise[:3], samples=4)
    with pytest.raises(HwmError, match="action_samples"):
        _cfg("hwm", action_samples=0)


def test_hwm_variant_needs_goal():
    with pytest.raises(HwmError, match="goal_dim"):
        GuidedVLA(preset("micro", vocab=VOCAB))
    model = GuidedVLA(_cfg()).eval()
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
    cfg = preset("micro", variant="hwm", encoder_path=str(micro_data / "enc"), steps=40, lr=3e-3, ema_decay=0.0,
                 shift_pixels=1)
    path = train_vla(cfg, micro_data / "ds", micro_data / "run", val_dataset=micro_data / "ds",
                     checkpoint_every=20, cache_dir=micro_data / "cache")
    return micro_data, path


def test_loss_decreases_and_checkpoint(trained):
    tmp, path = trained
    from hwm.models.encoder import load_frozen_encoder
    from hwm.models.vla.data_vla import build_data, encode_goals
    from hwm.training.vla import validate

    rows = [json.loads(line) for line in (tmp / "run/metrics.jsonl").read_text().splitlines()]
    model, norm, _ = load_policy_parts(path)
    data = build_data(tmp / "ds", model.cfg, normalizer=norm, cache_dir=tmp / "cache")
    goals = encode_goals(data.goal_images, load_frozen_encoder(tmp / "enc"))
    torch.manual_seed(0)
    untrained = validate(GuidedVLA(model.cfg), data, goals)["val_flow"]
    after = validate(model, data, goals)["val_flow"]
    assert after < 0.6 * untrained, (untrained, after)
    # The grounding head learned where the target is (offsets are 24 cm long; chance ~ their spread).
    ground0, ground1 = (validate(m, data, goals)["val_ground_cm"] for m in (GuidedVLA(model.cfg), model))
    assert ground1 < 0.5 * ground0, (ground0, ground1)
    assert model.locate_target(next(iter(BatchSampler(data, model.cfg, goals, train=False)))).shape == (8, 3)
    from hwm.training.vla import grounding_errors

    per = grounding_errors(model, data, goals)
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
    c["width_action"] = 48
    (wide / "config.json").write_text(json.dumps(c))
    with pytest.raises(CheckpointError, match="shape mismatch"):
        VlaPolicy.load(wide)
    c["variant"] = "nonsense"
    (wide / "config.json").write_text(json.dumps(c))
    with pytest.raises(HwmError, match="variant"):
        VlaPolicy.load(wide)


def test_grounding_needs_target_column(tmp_path):
    from hwm.models.vla.data_vla import build_data

    stage_episode(tmp_path / "staging", 0, _episode(0, target=False), fps=20)
    finalize(tmp_path / "ds", tmp_path / "staging", fps=20)
    with pytest.raises(HwmError, match="logic.target_position"):
        build_data(tmp_path / "ds", _cfg("logic"), cache_dir=None)
    data = build_data(tmp_path / "ds", _cfg("logic", grounding_weight=0.0), cache_dir=None)
    assert data.target is None


def test_place_target_destination_locates_where_a_put_in_leaves_its_object(tmp_path):
    from hwm.data.lerobot_format import DatasetReader
    from hwm.models.vla.data_vla import build_data, destination_targets

    world = np.arange(12, dtype=np.float32).reshape(4, 3)
    out = destination_targets(world, np.array([0, 0, 1, 1]), ACTIONS[:1] * 2 + ACTIONS[1:] * 2)
    assert (out[:2] == world[:2]).all() and (out[2:] == world[3]).all()  # the pick keeps the object itself
    stage_episode(tmp_path / "staging", 0, _episode(0), fps=20)
    finalize(tmp_path / "ds", tmp_path / "staging", fps=20)
    q = np.asarray(DatasetReader(tmp_path / "ds").column(0, "observation.state"))[:, :3]
    obj = build_data(tmp_path / "ds", _cfg("logic"), cache_dir=None, lead_in=False)
    dest = build_data(tmp_path / "ds", _cfg("logic", place_target="destination"), cache_dir=None, lead_in=False)
    scale = _cfg("logic").grounding_scale
    assert np.allclose(dest.target[:8], obj.target[:8])
    world_obj = obj.target * scale + q  # the held object follows the gripper
    world_dest = dest.target * scale + q
    assert np.allclose(world_dest[8:], world_obj[15], atol=1e-5)  # every put-in frame: where it was left
    assert not np.allclose(world_dest[8:14], world_obj[8:14], atol=1e-3)
    with pytest.raises(HwmError, match="place_target"):
        _cfg("logic", place_target="somewhere")


def test_resume_with_other_config_fails(trained):
    from hwm.training.vla import train_vla

    tmp, _ = trained
    cfg = preset("micro", variant="hwm", encoder_path=str(tmp / "enc"), steps=40, lr=1e-2)
    with pytest.raises(CheckpointError, match="lr"):
        train_vla(cfg, tmp / "ds", tmp / "run", cache_dir=tmp / "cache")


def test_save_policy_roundtrip_logic(tmp_path):

    torch.manual_seed(0)
    model = GuidedVLA(_cfg("logic")).eval()
    norm = _unit_normalizer()
    save_policy(tmp_path / "p", model, norm)
    again, norm2, _ = load_policy_parts(tmp_path / "p")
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
    model = GuidedVLA(preset("micro", variant="logic", vocab=VOCAB)).eval()
    norm = _unit_normalizer()
    save_policy(tmp_path / "p", model, norm)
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
    logic = GuidedVLA(_cfg("logic"))
    norm = _unit_normalizer()
    save_policy(tmp_path / "logic", logic, norm)
    hwm = GuidedVLA(_cfg("hwm"))
    n = warm_start(hwm, tmp_path / "logic")
    assert n == len(logic.state_dict())
    assert torch.equal(hwm.action.layers[0].mlp.up_proj.weight, logic.action.layers[0].mlp.up_proj.weight)


def test_warm_start_merges_the_goal_expert_of_one_policy_with_the_rest_of_another(tmp_path):
    from hwm.training.vla import warm_start

    norm = _unit_normalizer()
    torch.manual_seed(0)
    old_hwm = GuidedVLA(_cfg("hwm"))
    save_policy(tmp_path / "hwm", old_hwm, norm)
    torch.manual_seed(1)
    new_logic = GuidedVLA(_cfg("logic"))
    save_policy(tmp_path / "logic", new_logic, norm)
    torch.manual_seed(2)
    merged = GuidedVLA(_cfg("hwm"))
    n = warm_start(merged, f"{tmp_path / 'hwm'}+{tmp_path / 'logic'}")
    assert n == len(merged.state_dict())
    goal = [k for k in merged.state_dict() if k.startswith("goal")]
    assert goal and all(torch.equal(merged.state_dict()[k], old_hwm.state_dict()[k]) for k in goal)
    assert torch.equal(merged.action.layers[0].mlp.up_proj.weight, new_logic.action.layers[0].mlp.up_proj.weight)
    with pytest.raises(CheckpointError, match="empty folder"):
        warm_start(merged, f"{tmp_path / 'hwm'}+")


def test_augment_reports_how_far_the_content_moved():
    from hwm.models.vla.data_vla import augment

    cfg = _cfg("logic", color_jitter=0.0, shift_pixels=3)
    s = cfg.image_size
    img = torch.zeros(4, 2, 3, s, s)
    img[:, :, :, 10, 20] = 1.0  # one bright pixel at x = 20, y = 10
    out, moved = augment(img, cfg, torch.Generator().manual_seed(0))
    for b in range(4):
        for c in range(2):
            y, x = np.unravel_index(int(out[b, c, 0].argmax()), (s, s))
            assert np.allclose([(x - 20) * 2 / s, (y - 10) * 2 / s], moved[b, c].numpy())
    assert moved.abs().max() > 0


def test_a_camera_with_shift_zero_is_never_moved():
    from hwm.models.vla.data_vla import augment

    cfg = _cfg("logic", color_jitter=0.0, shift_pixels=[3, 0])
    assert cfg.camera_shifts == [3, 0]
    img = torch.rand(8, 2, 3, cfg.image_size, cfg.image_size)
    out, moved = augment(img, cfg, torch.Generator().manual_seed(0))
    assert torch.equal(out[:, 1], img[:, 1]) and not moved[:, 1].any()
    assert moved[:, 0].abs().max() > 0 and not torch.equal(out[:, 0], img[:, 0])
    with pytest.raises(HwmError, match="3 values for 2 cameras"):
        _cfg("logic", shift_pixels=[1, 2, 3])
    with pytest.raises(HwmError, match="non-negative"):
        _cfg("logic", shift_pixels=[-1, 0])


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
        _cfg("logic", primitive_weights={first: 0.0})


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
        _cfg("logic", max_segment_frames=0)


def test_frames_of_a_deliberate_mistake_can_be_left_out(tmp_path):
    from hwm.models.vla.data_vla import build_data, concat_data

    for i in range(2):
        stage_episode(tmp_path / "staging", i, _episode(i, injected=(2, 3, 4)), fps=20)
    finalize(tmp_path / "ds", tmp_path / "staging", fps=20)
    cfg = preset("micro", variant="logic", vocab=VOCAB, lead_in_frames=5)
    data = build_data(tmp_path / "ds", cfg, cache_dir=None)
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

    cfg = preset("micro", variant="logic", vocab=VOCAB, lead_in_frames=5)
    data = build_data(micro_data / "ds", cfg, cache_dir=micro_data / "cache")
    plain = build_data(micro_data / "ds", cfg, cache_dir=micro_data / "cache", lead_in=False)
    assert data.n_frames == plain.n_frames == len(plain) == 48
    assert len(data) == 48 + 3 * 2  # the two done frames (6, 7) of each episode's first subtask
    rows = np.arange(48, 54)
    assert data.frames_of(rows).tolist() == [6, 7, 22, 23, 38, 39]
    assert {data.text[r] for r in rows} == {ACTIONS[1]} and not data.done[rows].any()
    assert data.seg_end[rows].tolist() == [16, 16, 32, 32, 48, 48]
    b = BatchSampler(data, cfg, train=False).batch(rows[:1])
    k = cfg.chunk_size
    assert torch.equal(b["actions"][0], torch.from_numpy(data.action[6:6 + k]))  # the recorded retreat
    assert torch.equal(b["state"][0], torch.from_numpy(data.state[6]))
    reader = DatasetReader(micro_data / "ds")
    world = np.asarray(reader.column(0, "logic.target_position"), np.float32)
    q = np.asarray(reader.column(0, "observation.state"), np.float32)
    assert np.allclose(data.target[48], (world[8] - q[6, :3]) / cfg.grounding_scale, atol=1e-6)
    both = concat_data([data, data])
    assert len(both) == 108 and both.frames_of(np.array([54 + 48])).tolist() == [48 + 6]
    assert BatchSampler(both, cfg).batch(np.arange(100, 108))["actions"].shape == (8, k, 5)


def test_grounding_probe_reads_the_head_on_and_off_the_demonstrations_path(tmp_path):
    from hwm.models.vla.policy_vla import VlaPolicy
    from hwm.models.vla.probe_vla import format_probe, probe_grounding

    torch.manual_seed(0)
    save_policy(tmp_path / "p", GuidedVLA(preset("micro", variant="logic", vocab=VOCAB)).eval(), _unit_normalizer())
    probe = probe_grounding(VlaPolicy.load(tmp_path / "p"), layouts=1, samples=3, max_offset=0.1, near_samples=2)
    near = probe["near_grasp"]
    assert set(near) == {"pick table", "take-out basket_1"}
    for rows in near.values():
        assert [r["height_cm"] for r in rows] == [1, 3, 6] and all(r["n"] == 2 and r["chance_cm"] < 3 for r in rows)
        assert all(r["triangulated"]["n"] == 2 and np.isfinite(r["triangulated"]["gain"]) for r in rows)
    assert sum(b["n"] for b in probe["off_path"]) == 3  # every teleport lands in a band (all < 10 cm)
    assert sum(b["n"] for b in probe["on_path"]) > 10  # the expert's frames above 10 cm
    for b in probe["off_path"] + probe["on_path"]:
        assert b["band_cm"][0] <= b["chance_cm"] < b["band_cm"][1] and np.isfinite(b["gain"])
    assert set(probe["keypoint_median_px"]) == {"observation.images.agentview", "observation.images.wrist"}
    assert "| off path |" in format_probe("p", probe) and "| take-out basket_1 | +6 |" in format_probe("p", probe)
    save_policy(tmp_path / "q", GuidedVLA(preset("micro", variant="logic", vocab=VOCAB, grounding_weight=0.0)).eval(),
                _unit_normalizer())
    with pytest.raises(HwmError, match="no grounding head"):
        probe_grounding(VlaPolicy.load(tmp_path / "q"), layouts=1)


def test_the_policy_tracks_the_envs_command_from_its_own_actions(tmp_path):
    import gymnasium as gym

    import hwm.sim  # noqa: F401
    from hwm.models.vla.policy_vla import VlaPolicy

    torch.manual_seed(0)
    cfg = preset("micro", variant="logic", vocab=VOCAB, command_input=True)
    assert cfg.state_input_dim == cfg.state_dim + 4
    save_policy(tmp_path / "p", GuidedVLA(cfg).eval(), _unit_normalizer())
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
    src = GuidedVLA(preset("micro", variant="logic", vocab=VOCAB)).eval()
    save_policy(tmp_path / "p", src, _unit_normalizer())
    new = GuidedVLA(preset("micro", variant="logic", vocab=VOCAB, command_input=True))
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
    save_policy(tmp_path / "p", GuidedVLA(preset("micro", variant="logic", vocab=VOCAB)).eval(), _unit_normalizer())
    eval_vla._init_worker(str(tmp_path / "p"), None, 1, overrides={"n_action_steps": 1})
    assert eval_vla._POLICY.cfg.n_action_steps == 1 and eval_vla._POLICY.model.cfg.n_action_steps == 1
    job = eval_vla.Job("place wooden_tray_1", "short/butter_on_tray", 1, 9_000_001, max_steps=3)
    assert eval_vla.run_job(job)["steps"] == 3
    with pytest.raises(HwmError, match="hidden_size"):
        eval_vla.inference_config(eval_vla._POLICY.cfg, {"hidden_size": 8})
    with pytest.raises(HwmError, match="n_action_steps"):
        eval_vla.inference_config(eval_vla._POLICY.cfg, {"n_action_steps": 99})  # more than the chunk


def test_temporal_ensembling_executes_the_weighted_mean_of_every_live_chunks_plan(tmp_path):
    import dataclasses

    torch.manual_seed(0)
    save_policy(tmp_path / "p", GuidedVLA(preset("micro", variant="logic", vocab=VOCAB)).eval(), _unit_normalizer())
    policy = VlaPolicy.load(tmp_path / "p")
    k, n, m = policy.cfg.chunk_size, 2, 0.5
    policy.cfg = policy.model.cfg = dataclasses.replace(policy.cfg, n_action_steps=n, temporal_ensemble=m)
    chunks = []
    sample = policy.model.sample_actions

    def recording(batch, **kw):  # keep what each call planned, to recompute the mean here
        out = sample(batch, **kw)
        chunks.append(np.clip(out[0][0].numpy(), -1.0, 1.0))
        return out

    policy.model.sample_actions = recording
    obs = {c: np.zeros((16, 16, 3), np.uint8) for c in policy.cfg.cameras} | {"observation.state": np.zeros(5)}
    policy.reset(seed=0)
    overlap = 0
    for t in range(2 * k):
        got = policy.step(obs, ACTIONS[0]).action
        live = [(s, c) for s, c in zip(range(0, 2 * k, n), chunks, strict=False) if s <= t < s + k]
        w = np.exp(-m * np.arange(len(live)))
        want = sum(wi * c[t - s] for wi, (s, c) in zip(w, live, strict=True)) / w.sum()
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
        overlap = max(overlap, len(live))
    assert len(chunks) == 2 * k // n and overlap == k // n  # one chunk per n steps, k / n plans per step
    first = policy.step(obs, ACTIONS[1]).action  # new conditioning: the old plans no longer count
    np.testing.assert_allclose(first, chunks[-1][0], rtol=1e-5, atol=1e-6)


def test_fixed_noise_reuses_one_draw_per_subtask_and_scale_zero_is_deterministic(tmp_path):
    import dataclasses

    torch.manual_seed(0)
    save_policy(tmp_path / "p", GuidedVLA(preset("micro", variant="logic", vocab=VOCAB)).eval(), _unit_normalizer())
    policy = VlaPolicy.load(tmp_path / "p")
    noises = []
    sample = policy.model.sample_actions

    def recording(batch, noise=None, **kw):
        noises.append(noise.clone())
        return sample(batch, noise=noise, **kw)

    policy.model.sample_actions = recording
    obs = {c: np.zeros((16, 16, 3), np.uint8) for c in policy.cfg.cameras} | {"observation.state": np.zeros(5)}

    def run(actions: list[str], **settings) -> list[np.ndarray]:
        policy.cfg = policy.model.cfg = dataclasses.replace(policy.cfg, n_action_steps=1, **settings)
        policy.reset(seed=3)
        noises.clear()
        return [policy.step(obs, a).action for a in actions]

    default = run([ACTIONS[0]] * 3)
    assert not torch.equal(noises[0], noises[1])  # a fresh draw per chunk
    first_draws = [n.clone() for n in noises]
    run([ACTIONS[0]] * 3 + [ACTIONS[1]] * 2, fixed_noise=True)
    assert torch.equal(noises[0], first_draws[0])  # the same generator stream starts it
    assert all(torch.equal(n, noises[0]) for n in noises[1:3])  # kept within the subtask
    assert not torch.equal(noises[3], noises[0]) and torch.equal(noises[4], noises[3])  # redrawn for the next
    half = run([ACTIONS[0]], fixed_noise=False, noise_scale=0.5)
    assert torch.allclose(noises[0], 0.5 * first_draws[0])
    assert not np.allclose(half[0], default[0])
    zero_a = run([ACTIONS[0]] * 2, noise_scale=0.0)
    zero_b = run([ACTIONS[0]] * 2, noise_scale=0.0)
    assert not noises[0].any()
    np.testing.assert_array_equal(zero_a[0], zero_b[0])
    with pytest.raises(HwmError, match="noise_scale"):
        _cfg("hwm", noise_scale=-1.0)
    with pytest.raises(HwmError, match="fixed_noise"):
        _cfg("hwm", fixed_noise="yes")


def test_goal_delta_starts_as_the_plain_goal_expert_and_then_reads_the_change():
    from hwm.models.vla.modeling_vla import pool_tokens, space_to_depth

    x = torch.randn(2, 16, 3)
    blocks = space_to_depth(x, 4).reshape(2, 4, 4, 3)  # each pooled token's 2x2 block of the 4x4 grid
    assert torch.allclose(blocks.mean(2), pool_tokens(x, 4), atol=1e-6)
    torch.manual_seed(0)
    plain = GuidedVLA(_cfg()).eval()
    delta = GuidedVLA(_cfg(goal_delta=True)).eval()
    missing = delta.load_state_dict(plain.state_dict(), strict=False).missing_keys
    assert sorted(missing) == ["goal_delta_proj.bias", "goal_delta_proj.weight"]
    b = _batch(plain.cfg)
    noise = torch.randn(3, plain.cfg.chunk_size, 5)
    with pytest.raises(HwmError, match="goal_start_tokens"):
        delta.sample_actions(b, noise=noise)
    b["goal_start_tokens"] = torch.randn_like(b["goal_tokens"])
    # zero-initialised: a warm start from a policy without it acts exactly as that policy
    assert torch.allclose(plain.sample_actions(b, noise=noise)[0], delta.sample_actions(b, noise=noise)[0])
    torch.nn.init.normal_(delta.goal_delta_proj.weight, std=0.5)
    moved = dict(b, goal_start_tokens=b["goal_start_tokens"] + 1.0)
    same = dict(b, goal_start_tokens=b["goal_tokens"])  # no change between the first frame and the goal
    d0, d1 = delta.sample_actions(b, noise=noise)[0], delta.sample_actions(moved, noise=noise)[0]
    assert not torch.allclose(d0, d1, atol=1e-3)  # the change is read
    assert torch.allclose(delta.sample_actions(same, noise=noise)[0], plain.sample_actions(b, noise=noise)[0],
                          atol=1e-5)
    with pytest.raises(HwmError, match="goal_delta"):
        _cfg("logic", goal_delta=True)


def test_goal_delta_data_and_policy_use_the_subtasks_first_frame(micro_data):
    from hwm.models.encoder import load_frozen_encoder
    from hwm.models.vla.data_vla import build_data, encode_goals

    tmp = micro_data
    enc = load_frozen_encoder(tmp / "enc")
    cfg = preset("micro", variant="hwm", goal_delta=True, vocab=VOCAB, goal_dim=enc.dim,
                 goal_tokens=enc.num_tokens)
    plain = build_data(tmp / "ds", preset("micro", variant="hwm", vocab=VOCAB), cache_dir=tmp / "cache")
    data = build_data(tmp / "ds", cfg, cache_dir=tmp / "cache")
    assert len(data.goal_images) == 2 * len(plain.goal_images)  # a first frame after every keyframe
    goals = encode_goals(data.goal_images, enc)
    first = np.flatnonzero(np.r_[True, np.diff(data.goal_index[:data.n_frames]) != 0])  # segments' first rows
    b = BatchSampler(data, cfg, goals, train=False).batch(first)
    assert data.images.shape[-1] == data.goal_images.shape[-1]  # micro: frames cached at the dataset's size
    want = encode_goals(np.ascontiguousarray(data.images[first, 0]), enc)  # agent view of each first frame
    assert b["goal_start_tokens"].shape == b["goal_tokens"].shape
    assert not torch.allclose(b["goal_start_tokens"], b["goal_tokens"])
    assert torch.allclose(b["goal_start_tokens"], want, atol=1e-5)
    # Serving: phi of the first observation after a new subtask, kept until the conditioning changes.
    torch.manual_seed(0)
    policy = VlaPolicy(GuidedVLA(cfg).eval(), _unit_normalizer())
    rng = np.random.default_rng(0)

    def obs():
        o = {c: rng.integers(0, 255, (32, 32, 3), dtype=np.uint8) for c in CAMERAS}
        o["observation.state"] = np.zeros(5, np.float32)
        return o

    with pytest.raises(CheckpointError, match="encoder"):
        policy.step(obs(), ACTIONS[0], torch.zeros(enc.num_tokens, enc.dim))
    policy.attach_encoder(enc)
    policy.reset()
    o0 = obs()
    goal = policy.goal_from_image(o0[CAMERAS[0]])
    policy.step(o0, ACTIONS[0], goal)
    start = policy._start.clone()
    assert torch.allclose(start, policy.goal_from_image(o0[CAMERAS[0]]))
    policy.step(obs(), ACTIONS[0], goal)
    assert torch.equal(policy._start, start)  # the same subtask keeps its first frame
    o2 = obs()
    policy.step(o2, ACTIONS[1], goal)  # a new subtask takes its own
    assert torch.allclose(policy._start, policy.goal_from_image(o2[CAMERAS[0]]))


def test_goal_destination_starts_as_before_then_moves_the_actions_with_the_predicted_spot():
    torch.manual_seed(0)
    plain = GuidedVLA(_cfg()).eval()
    dest = GuidedVLA(_cfg(goal_destination=True)).eval()
    missing = dest.load_state_dict(plain.state_dict(), strict=False).missing_keys
    assert sorted(missing) == ["destination_head.0.bias", "destination_head.0.weight", "destination_head.2.bias",
                               "destination_head.2.weight", "destination_pos", "destination_proj.bias",
                               "destination_proj.weight"]
    b = _batch(plain.cfg)
    b["goal_start_tokens"] = torch.randn_like(b["goal_tokens"])
    noise = torch.randn(3, plain.cfg.chunk_size, 5)
    with pytest.raises(HwmError, match="pose"):
        dest.sample_actions(b, noise=noise)
    b["pose"] = torch.randn(3, 4)
    with pytest.raises(HwmError, match="destination_mask"):
        dest.sample_actions(b, noise=noise)
    b["destination_mask"] = torch.tensor([True, True, True])
    # zero-initialised: a warm start acts exactly as the policy it came from
    assert torch.allclose(plain.sample_actions(b, noise=noise)[0], dest.sample_actions(b, noise=noise)[0])
    # the prediction is a softmax-weighted mean of per-cell estimates, one point per sample
    assert dest.predict_destination(b).shape == (3, 3)
    torch.nn.init.normal_(dest.destination_proj.weight, std=0.5)
    moved = dict(b, pose=b["pose"] + torch.tensor([0.05, 0.0, 0.0, 0.0]))  # the gripper elsewhere, same goal
    assert not torch.allclose(dest.sample_actions(b, noise=noise)[0], dest.sample_actions(moved, noise=noise)[0],
                              atol=1e-4)
    # rows that are not places / put-ins do not read it: they act as without the head
    off = dict(b, destination_mask=torch.tensor([False, False, False]))
    assert torch.allclose(dest.sample_actions(off, noise=noise)[0], plain.sample_actions(b, noise=noise)[0])
    with pytest.raises(HwmError, match="goal_destination"):
        _cfg("logic", goal_destination=True)


def test_goal_destination_learns_where_each_segment_ends(micro_data):
    from hwm.data.lerobot_format import DatasetReader
    from hwm.models.encoder import load_frozen_encoder
    from hwm.models.vla.data_vla import build_data, encode_goals

    tmp = micro_data
    enc = load_frozen_encoder(tmp / "enc")
    cfg = preset("micro", variant="hwm", goal_destination=True, vocab=VOCAB, goal_dim=enc.dim,
                 goal_tokens=enc.num_tokens, lead_in_frames=0)
    data = build_data(tmp / "ds", cfg, cache_dir=tmp / "cache")
    reader = DatasetReader(tmp / "ds")
    world = np.asarray(reader.column(0, "logic.target_position"), np.float32)
    sub = np.asarray(reader.column(0, "logic.subtask_index"))
    n = len(world)
    for m in np.unique(sub):  # every frame of a segment names the object's position at the segment's end
        frames = np.flatnonzero(sub == m)
        assert np.allclose(data.destination[frames] * cfg.grounding_scale, world[frames[-1]], atol=1e-6)
    assert not np.allclose(data.destination[:n] * cfg.grounding_scale, world)  # not the per-frame position
    goals = encode_goals(data.goal_images, enc)
    sampler = BatchSampler(data, cfg, goals, seed=0)
    batch = sampler.batch(np.arange(8))
    assert batch["destination"].shape == (8, 3) and batch["pose"].shape == (8, 4)
    places = [a.startswith(("(place ", "(put-in ")) for a in data.logic_action]
    assert any(places) and not all(places)
    rows = np.r_[np.flatnonzero(places)[:4], np.flatnonzero(~np.asarray(places))[:4]]
    batch = sampler.batch(rows)
    assert batch["destination_mask"].tolist() == [True] * 4 + [False] * 4  # the loss reads places only
    torch.manual_seed(0)
    model = GuidedVLA(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    errors = []
    for _ in range(40):  # the destination loss is part of the policy's objective, and it falls
        loss, metrics = model.loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        errors.append(float(metrics["dest_cm"]))
    assert errors[-1] < 0.5 * errors[0]
    # Serving: the head's point for the subtask (metres), computed once from the goal and the first frame.
    policy = VlaPolicy(model.eval(), _unit_normalizer())
    policy.attach_encoder(enc)
    policy.reset()
    rng = np.random.default_rng(0)
    o = {c: rng.integers(0, 255, (32, 32, 3), dtype=np.uint8) for c in CAMERAS}
    o["observation.state"] = np.zeros(5, np.float32)
    goal = policy.goal_from_image(o[CAMERAS[0]])
    policy.step(o, ACTIONS[0], goal)  # a pick: no point
    assert policy.destination is None
    policy.step(o, ACTIONS[1], goal)
    first = policy.destination.copy()
    assert first.shape == (3,) and np.isfinite(first).all()
    policy.step(o, ACTIONS[1], goal + 1.0)  # a new subgoal: a new point
    assert not np.allclose(policy.destination, first)


def test_destination_action_reads_the_point_in_every_action_token_and_the_teacher_point_in_training(micro_data):
    from hwm.models.encoder import load_frozen_encoder
    from hwm.models.vla.data_vla import build_data, encode_goals

    torch.manual_seed(0)
    plain = GuidedVLA(_cfg(goal_destination=True)).eval()
    act = GuidedVLA(_cfg(goal_destination=True, destination_action=True)).eval()
    missing = act.load_state_dict(plain.state_dict(), strict=False).missing_keys
    assert sorted(missing) == ["destination_action_proj.bias", "destination_action_proj.weight"]
    b = _batch(plain.cfg)
    b.update(goal_start_tokens=torch.randn_like(b["goal_tokens"]), pose=torch.randn(3, 4),
             destination_mask=torch.tensor([True, True, False]))
    noise = torch.randn(3, plain.cfg.chunk_size, 5)
    # zero-initialised: a warm start acts as before
    assert torch.allclose(plain.sample_actions(b, noise=noise)[0], act.sample_actions(b, noise=noise)[0])
    torch.nn.init.normal_(act.destination_action_proj.weight, std=0.5)
    far = dict(b, destination_input=torch.randn(3, 3) * 3)  # another point, everything else the same
    base, moved = act.sample_actions(b, noise=noise)[0], act.sample_actions(far, noise=noise)[0]
    assert not torch.allclose(base[:2], moved[:2], atol=1e-4)  # the places read it ...
    assert torch.allclose(base[2], moved[2])  # ... the pick does not
    # the cached prefix carries the condition: sampling with and without the cache agree
    assert torch.allclose(act.sample_actions(far, noise=noise, use_cache=False)[0], moved, atol=1e-5)
    with pytest.raises(HwmError, match="goal_destination"):
        _cfg(destination_action=True)
    with pytest.raises(HwmError, match="destination_input"):
        _cfg(goal_destination=True, destination_input="oracle")
    # Training with destination_input='demo': place rows read the true end point plus noise; validation does not
    enc = load_frozen_encoder(micro_data / "enc")
    cfg = preset("micro", variant="hwm", goal_destination=True, destination_input="demo", destination_noise=0.01,
                 vocab=VOCAB, goal_dim=enc.dim, goal_tokens=enc.num_tokens, lead_in_frames=0)
    data = build_data(micro_data / "ds", cfg, cache_dir=micro_data / "cache")
    goals = encode_goals(data.goal_images, enc)
    batch = BatchSampler(data, cfg, goals, seed=0).batch(np.arange(len(data)))
    err = (batch["destination_input"] - batch["destination"]) * cfg.grounding_scale
    assert 0.005 < float(err.std()) < 0.015
    assert "destination_input" not in BatchSampler(data, cfg, goals, seed=0, train=False).batch(np.arange(8))


def test_refitting_the_destination_head_on_vwm_subgoals_changes_only_the_head(micro_data, tmp_path):
    from safetensors.torch import load_file

    from hwm.models.encoder import load_frozen_encoder
    from hwm.models.io import WEIGHTS_FILE
    from hwm.models.vla.destination_vla import fit_destination
    from hwm.models.vwm.configuration_vwm import preset as vwm_preset
    from hwm.models.vwm.modeling_vwm import VisualWorldModel

    tmp = micro_data
    enc = load_frozen_encoder(tmp / "enc")
    VisualWorldModel(vwm_preset("micro", feature_dim=enc.dim, feature_tokens=enc.num_tokens)).save(tmp_path / "vwm")
    torch.manual_seed(0)
    cfg = preset("micro", variant="hwm", goal_destination=True, vocab=VOCAB, goal_dim=enc.dim,
                 goal_tokens=enc.num_tokens)
    save_policy(tmp_path / "policy", GuidedVLA(cfg), _unit_normalizer())
    plain = preset("micro", variant="hwm", vocab=VOCAB, goal_dim=enc.dim, goal_tokens=enc.num_tokens)
    save_policy(tmp_path / "plain", GuidedVLA(plain), _unit_normalizer())
    with pytest.raises(HwmError, match="destination head"):
        fit_destination(tmp_path / "plain", tmp_path / "vwm", tmp / "enc", [tmp / "ds"], tmp_path / "x")
    report = fit_destination(tmp_path / "policy", tmp_path / "vwm", tmp / "enc", [tmp / "ds"], tmp_path / "out",
                             steps=30, lr=1e-2)
    assert report["pairs"] == 3 and report["val_pairs"] == 1  # one put-in per micro episode, the last one held out
    assert report["before"]["f_pred_mean_cm"] > 0 and "f_goal_mean_cm" in report["after"]
    old, new = load_file(str(tmp_path / "policy" / WEIGHTS_FILE)), load_file(str(tmp_path / "out" / WEIGHTS_FILE))
    changed = sorted(k for k in old if not torch.equal(old[k], new[k]))
    assert changed and all(k.startswith("destination_") and not k.startswith("destination_proj") for k in changed)
    assert VlaPolicy.load(tmp_path / "out").cfg.goal_destination  # a loadable policy


def test_goal_pred_mix_trains_on_the_vwm_subgoal_of_each_segment(micro_data, tmp_path):
    from hwm.models.encoder import load_frozen_encoder
    from hwm.models.vla.data_vla import build_data, encode_goals, predict_goals
    from hwm.models.vwm.configuration_vwm import preset as vwm_preset
    from hwm.models.vwm.modeling_vwm import VisualWorldModel

    tmp = micro_data
    enc = load_frozen_encoder(tmp / "enc")
    vwm = VisualWorldModel(vwm_preset("micro", feature_dim=enc.dim, feature_tokens=enc.num_tokens)).eval()
    with pytest.raises(HwmError, match="vwm_path"):
        preset("micro", variant="hwm", vocab=VOCAB, goal_pred_mix=0.5)
    cfg = preset("micro", variant="hwm", vocab=VOCAB, goal_dim=enc.dim, goal_tokens=enc.num_tokens,
                 goal_pred_mix=1.0, vwm_path=str(tmp_path / "vwm"), goal_delta=True, lead_in_frames=0)
    data = build_data(tmp / "ds", cfg, cache_dir=tmp / "cache")
    assert len(data.pred_queries["row"]) == 6  # two segments in each of the three micro episodes
    goals = encode_goals(data.goal_images, enc)
    pred = predict_goals(data.pred_queries, goals, enc, vwm)
    rows = torch.as_tensor(data.pred_queries["row"])
    assert not torch.allclose(pred[rows], goals[rows])  # the keyframe rows hold f_pred
    starts = rows + 1
    assert torch.equal(pred[starts], goals[starts])  # the first-frame rows stay phi of the frame
    with pytest.raises(HwmError, match="predict_goals"):
        BatchSampler(data, cfg, goals)
    idx = np.arange(8)
    trained = BatchSampler(data, cfg, goals, pred_tokens=pred).batch(idx)
    assert torch.equal(trained["goal_tokens"], pred[torch.from_numpy(data.goal_index[idx])])
    held_out = BatchSampler(data, cfg, goals, pred_tokens=pred, train=False).batch(idx)  # validation: f_goal
    assert torch.equal(held_out["goal_tokens"], goals[torch.from_numpy(data.goal_index[idx])])
