import json

import numpy as np
import pytest
import torch

from hwm.configs import undocumented
from hwm.data.lerobot_format import CAMERAS, Episode, finalize, stage_episode
from hwm.models.encoder import EncoderOutput, VisionEncoder, load_frozen_encoder, preset
from hwm.models.encoder.configuration_encoder import CLASSES, config_parts
from hwm.models.encoder.features import FeatureCache, FeatureCacheError, cache_features
from hwm.models.encoder.modeling_encoder import MaskedPatchAutoencoder, patchify
from hwm.models.io import CheckpointError
from hwm.training.encoder import train_encoder


def _episode(seed: int, n: int = 8) -> Episode:
    rng = np.random.default_rng(seed)
    ep = Episode("short/pick_bowl", "pick up the black bowl", meta={"seed": seed})
    for t in range(n):
        img = rng.integers(0, 255, size=(32, 32, 3), dtype=np.uint8)
        ep.add({"observation.state": np.zeros(5, np.float32), "action": np.zeros(5, np.float32),
                "logic.state": "(handempty)", "logic.action": "(pick black_bowl_1 table)",
                "logic.subtask_index": 0, "logic.keyframe": t == n - 1, "logic.subtask_done": t == n - 1},
               {cam: img for cam in CAMERAS})
    return ep


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("enc")
    for i in range(2):
        stage_episode(tmp / "staging", i, _episode(i, 8 + i), fps=20)
    finalize(tmp / "ds", tmp / "staging", fps=20)
    return tmp / "ds"


def test_shapes_and_input_types():
    enc = VisionEncoder(preset("micro")).eval()
    imgs = torch.randint(0, 256, (3, 3, 40, 40), dtype=torch.uint8)  # resized to 32 px
    out = enc.encode(imgs)
    assert isinstance(out, EncoderOutput)
    assert out.tokens.shape == (3, enc.num_tokens, enc.dim) == (3, 16, 32)
    assert out.pooled.shape == (3, 32)
    same = enc.encode(imgs.float() / 255)
    assert torch.allclose(out.tokens, same.tokens, atol=1e-5)
    hwc = enc.encode(imgs.permute(0, 2, 3, 1))
    assert torch.allclose(out.tokens, hwc.tokens, atol=1e-5)
    with pytest.raises(ValueError):
        enc.encode(torch.zeros(3, 32, 32))


def test_patchify_matches_patch_grid():
    x = torch.arange(2 * 3 * 16 * 16, dtype=torch.float32).reshape(2, 3, 16, 16)
    p = patchify(x, 8)
    assert p.shape == (2, 4, 8 * 8 * 3)
    assert torch.equal(p[0, 1].reshape(8, 8, 3)[..., 0], x[0, 0, :8, 8:])  # patch 1 = top-right


def test_pretraining_loss_falls_and_frozen_round_trip(tmp_path, tiny_dataset):
    parts = config_parts("micro", steps=12, lr=3e-3, batch_size=4)
    cfg = parts["model"]
    path = train_encoder(cfg, parts["training"], [tiny_dataset], tmp_path / "run", checkpoint_every=12)
    hist = [json.loads(line) for line in (tmp_path / "run/metrics.jsonl").read_text().splitlines()]
    assert hist[-1]["loss"] < hist[0]["loss"]
    enc = load_frozen_encoder(tmp_path / "run")  # the run folder works as well as run/model
    assert not enc.training and not any(p.requires_grad for p in enc.parameters())
    enc2 = load_frozen_encoder(path)
    x = torch.rand(2, 3, 32, 32)
    assert torch.equal(enc.encode(x).tokens, enc2.encode(x).tokens)
    assert json.loads((path / "config.json").read_text())["training"]["steps"] == 12
    m = MaskedPatchAutoencoder(cfg)
    loss, metrics = m.loss(torch.randint(0, 256, (2, 3, 32, 32), dtype=torch.uint8))
    assert loss.ndim == 0 and "recon_masked" in metrics


def test_missing_and_mismatched_checkpoints(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        load_frozen_encoder(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(CheckpointError, match="config.json is missing"):
        load_frozen_encoder(tmp_path / "empty")
    VisionEncoder(preset("micro")).save(tmp_path / "a")
    VisionEncoder(preset("micro", hidden_size=48)).save(tmp_path / "b")
    (tmp_path / "a/model.safetensors").replace(tmp_path / "b/model.safetensors")
    with pytest.raises(CheckpointError, match="shape mismatch"):
        load_frozen_encoder(tmp_path / "b")
    with pytest.raises(CheckpointError, match="model.safetensors is missing"):
        load_frozen_encoder(tmp_path / "a")
    cfg = json.loads((tmp_path / "b/config.json").read_text())
    (tmp_path / "b/config.json").write_text(json.dumps({**cfg, "type": "lwm"}))
    with pytest.raises(CheckpointError, match="expected 'encoder'"):
        load_frozen_encoder(tmp_path / "b")
    with pytest.raises(CheckpointError, match="no SigLIP checkpoint"):
        VisionEncoder(preset("paper", pretrained_path=str(tmp_path / "siglip")))


def test_feature_cache_round_trip(tmp_path, tiny_dataset):
    enc_dir = VisionEncoder(preset("micro")).save(tmp_path / "enc")
    out = cache_features(tiny_dataset, enc_dir, tmp_path / "cache", batch_size=4)
    cache = FeatureCache(out, encoder_path=enc_dir)
    assert len(cache) == 2 and cache.num_tokens == 16 and cache.dim == 32
    tok = cache.tokens(1, 3, "wrist")
    assert tok.shape == (16, 32) and tok.dtype == torch.float32
    assert cache.episode_tokens(1, "observation.images.agentview").shape == (9, 16, 32)
    from hwm.data.lerobot_format import DatasetReader

    frame = torch.from_numpy(DatasetReader(tiny_dataset).video(1, CAMERAS[1])[3]).permute(2, 0, 1)[None]
    direct = load_frozen_encoder(enc_dir).encode(frame).tokens[0]
    assert torch.allclose(tok, direct, atol=2e-2)
    other = VisionEncoder(preset("micro")).save(tmp_path / "enc2")
    torch.manual_seed(5)
    VisionEncoder(preset("micro")).save(other)
    with pytest.raises(FeatureCacheError, match="made by encoder"):
        FeatureCache(out, encoder_path=other)
    with pytest.raises(FeatureCacheError, match="not a feature cache"):
        FeatureCache(tmp_path)


def test_every_config_field_is_documented_and_overrides_reach_their_part():
    for cls in CLASSES.values():
        assert undocumented(cls) == [], cls.__name__
    parts = config_parts("micro", hidden_size=48, mask_ratio=0.5)
    assert parts["model"].hidden_size == 48 and parts["training"].mask_ratio == 0.5
    from hwm.configs import ConfigError

    with pytest.raises(ConfigError, match="did you mean mask_ratio"):
        config_parts("micro", mask_rati=0.5)


def test_a_format_1_encoder_still_loads(tmp_path):
    enc = VisionEncoder(preset("micro")).eval()
    enc.save(tmp_path / "enc")
    flat = {"type": "encoder", "format_version": 1, "backbone": "tiny", "pretrained_path": None, "image_size": 32,
            "patch_size": 8, "hidden_size": 32, "num_layers": 2, "num_heads": 2, "intermediate_size": 64,
            "mask_ratio": 0.3, "steps": 4, "batch_size": 4, "lr": 1e-3, "warmup_steps": 1, "seed": 0}
    (tmp_path / "enc/config.json").write_text(json.dumps(flat))
    old = load_frozen_encoder(tmp_path / "enc")
    assert old.training_cfg.steps == 4 and old.cfg.hidden_size == 32
    x = torch.rand(2, 3, 32, 32)
    assert torch.equal(old.encode(x).tokens, enc.encode(x).tokens)
