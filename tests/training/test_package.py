import json

import pytest

from hwm.errors import HwmError
from hwm.models.encoder.configuration_encoder import preset
from hwm.models.encoder.modeling_encoder import VisionEncoder
from hwm.training.package import package, verify


def test_packaged_checkpoints_verify_and_a_corrupt_file_is_named(tmp_path):
    VisionEncoder(preset("micro")).save(tmp_path / "run" / "encoder")
    recipe = {"encoder": {"source": str(tmp_path / "run" / "encoder"), "command": "hwm train encoder ...",
                          "seed": 0}}
    m = package(recipe, tmp_path / "ckpt")
    assert m["components"]["encoder"]["command"].startswith("hwm train encoder")
    assert verify(tmp_path / "ckpt")["total_mb"] < 1
    weights = tmp_path / "ckpt" / "encoder" / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:-10])
    with pytest.raises(HwmError, match="encoder/model.safetensors"):
        verify(tmp_path / "ckpt")
    with pytest.raises(HwmError, match="limit"):
        package(recipe, tmp_path / "small", limit_mb=1e-6)


def test_float16_packaging_halves_the_weights_and_the_model_still_loads(tmp_path):
    import torch

    enc = VisionEncoder(preset("micro"))
    enc.save(tmp_path / "run" / "encoder")
    recipe = {"encoder": {"source": str(tmp_path / "run" / "encoder"), "command": "...", "seed": 0}}
    full = package(recipe, tmp_path / "f32")["components"]["encoder"]["files"]["model.safetensors"]["bytes"]
    half = package(recipe, tmp_path / "f16", float16=True)
    assert half["components"]["encoder"]["stored_dtype"] == "float16"
    assert half["components"]["encoder"]["files"]["model.safetensors"]["bytes"] < 0.7 * full
    verify(tmp_path / "f16")
    from hwm.models.encoder.modeling_encoder import load_frozen_encoder

    loaded = load_frozen_encoder(tmp_path / "f16" / "encoder")
    assert all(p.dtype == torch.float32 for p in loaded.parameters())
    images = torch.rand(2, 3, 32, 32)  # any size: resized to the encoder's input
    with torch.no_grad():
        a, b = enc.eval().encode(images).tokens, loaded.encode(images).tokens
    assert torch.allclose(a, b, atol=5e-2) and not torch.equal(a, b)


def test_packaging_only_some_components_keeps_the_others_byte_for_byte(tmp_path):
    import torch

    for name in ("a", "b"):
        VisionEncoder(preset("micro")).save(tmp_path / "run" / name)
    recipe = {n: {"source": str(tmp_path / "run" / n), "command": f"make {n}", "seed": 0} for n in ("a", "b")}
    first = package(recipe, tmp_path / "ckpt", float16=True)
    kept = (tmp_path / "ckpt" / "b" / "model.safetensors").stat().st_mtime_ns
    torch.manual_seed(1)
    VisionEncoder(preset("micro")).save(tmp_path / "run" / "a2")
    recipe["a"] = {"source": str(tmp_path / "run" / "a2"), "command": "make a again", "seed": 1}
    second = package(recipe, tmp_path / "ckpt", float16=True, only=["a"])
    assert list(second["components"]) == ["a", "b"] and second["components"]["a"]["command"] == "make a again"
    assert second["components"]["b"] == first["components"]["b"]
    assert (tmp_path / "ckpt" / "b" / "model.safetensors").stat().st_mtime_ns == kept
    assert (second["components"]["a"]["files"]["model.safetensors"]["sha256"]
            != first["components"]["a"]["files"]["model.safetensors"]["sha256"])
    verify(tmp_path / "ckpt")
    with pytest.raises(HwmError, match="not in the recipe"):
        package(recipe, tmp_path / "ckpt", only=["c"])


def test_a_recipe_can_change_how_a_packaged_policy_acts_and_the_manifest_says_so(tmp_path):
    import json

    from hwm.data.normalize import Normalizer
    from hwm.models.vla.configuration_vla import INFERENCE_PRESETS, TRAINING_PRESETS, VlaDerived
    from hwm.models.vla.configuration_vla import preset as vla_preset
    from hwm.models.vla.modeling_vla import GuidedVLA
    from hwm.models.vla.policy_vla import VlaPolicy, save_policy
    from hwm.models.vla.text_vla import build_vocab, suite_texts

    unit = Normalizer({"observation.state": {"mean": [0.0] * 5, "std": [1.0] * 5},
                       "action": {"q01": [-1.0] * 5, "q99": [1.0] * 5}},
                      {"observation.state": "mean_std", "action": "quantile"})
    policy = GuidedVLA(vla_preset("micro", variant="logic"), VlaDerived(vocab=build_vocab(suite_texts())))
    save_policy(tmp_path / "run" / "vla", policy, unit, TRAINING_PRESETS["micro"], INFERENCE_PRESETS["micro"])
    recipe = {"vla": {"source": str(tmp_path / "run" / "vla"), "command": "hwm train vla ...", "seed": 0,
                      "set": {"n_action_steps": 1}}}
    m = package(recipe, tmp_path / "ckpt")
    assert m["components"]["vla"]["set"] == {"n_action_steps": 1}
    assert m["components"]["vla"]["config"]["inference"]["n_action_steps"] == 1
    source = json.loads((tmp_path / "run" / "vla" / "config.json").read_text())
    assert source["inference"]["n_action_steps"] == 2  # the source as it is
    verify(tmp_path / "ckpt")
    assert VlaPolicy.load(tmp_path / "ckpt" / "vla").inference.n_action_steps == 1
    recipe["vla"]["set"] = {"n_action_step": 1}
    with pytest.raises(HwmError, match="n_action_step"):
        package(recipe, tmp_path / "other")


def test_refresh_re_records_rewritten_configs_but_never_a_changed_weight_file(tmp_path):
    import json

    from hwm.training.package import refresh

    VisionEncoder(preset("micro")).save(tmp_path / "run" / "a")
    package({"a": {"source": str(tmp_path / "run" / "a"), "command": "x", "seed": 0}}, tmp_path / "ckpt")
    cfg_path = tmp_path / "ckpt" / "a" / "config.json"
    cfg = json.loads(cfg_path.read_text())
    cfg_path.write_text(json.dumps(cfg, indent=4))  # a format upgrade rewrites it
    with pytest.raises(HwmError, match="config.json does not match"):
        verify(tmp_path / "ckpt")
    m = refresh(tmp_path / "ckpt")
    assert m["components"]["a"]["config"] == cfg
    verify(tmp_path / "ckpt")
    weights = tmp_path / "ckpt" / "a" / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:-1] + b"\0")
    with pytest.raises(HwmError, match="only re-records config.json"):
        refresh(tmp_path / "ckpt")


def test_a_malformed_manifest_is_one_error_naming_it(tmp_path):
    VisionEncoder(preset("micro")).save(tmp_path / "run" / "a")
    package({"a": {"source": str(tmp_path / "run" / "a"), "command": "x", "seed": 0}}, tmp_path / "ckpt")
    manifest = tmp_path / "ckpt" / "manifest.json"
    manifest.write_text(manifest.read_text()[:40])
    with pytest.raises(HwmError, match="malformed JSON") as err:
        verify(tmp_path / "ckpt")
    assert str(manifest) in str(err.value) and "\n" not in str(err.value)
    manifest.write_text("[1, 2]")
    with pytest.raises(HwmError, match="not a checkpoints manifest"):
        verify(tmp_path / "ckpt")


def test_float16_packaging_records_the_digest_of_what_it_stores(tmp_path):
    from hwm.models.encoder.modeling_encoder import load_frozen_encoder
    from hwm.models.integrity import DIGEST_KEY
    from hwm.models.io import read_weights

    VisionEncoder(preset("micro")).save(tmp_path / "run" / "a")
    package({"a": {"source": str(tmp_path / "run" / "a"), "command": "x", "seed": 0}}, tmp_path / "ckpt",
            float16=True)
    (tmp_path / "ckpt" / "manifest.json").unlink()  # without its manifest the file still vouches for itself
    _, meta = read_weights(tmp_path / "ckpt" / "a")
    assert meta[DIGEST_KEY] != read_weights(tmp_path / "run" / "a")[1][DIGEST_KEY]
    load_frozen_encoder(tmp_path / "ckpt" / "a")


@pytest.mark.parametrize("float16", [False, True])
def test_packaging_refuses_weights_that_would_not_load(tmp_path, float16):
    import torch

    enc = VisionEncoder(preset("micro"))
    with torch.no_grad():
        next(p for p in enc.parameters() if p.dim() > 1).view(-1)[0] = float("nan")
    enc.save(tmp_path / "run" / "a")
    with pytest.raises(HwmError, match="non-finite"):
        package({"a": {"source": str(tmp_path / "run" / "a"), "command": "x", "seed": 0}}, tmp_path / "ckpt",
                float16=float16)


def test_stamp_records_the_digest_in_older_weight_files_without_changing_a_tensor(tmp_path):
    import hashlib
    import json

    from safetensors.torch import load_file, save_file

    from hwm.models.integrity import DIGEST_KEY, read_header
    from hwm.training.package import stamp

    VisionEncoder(preset("micro")).save(tmp_path / "run" / "a")
    package({"a": {"source": str(tmp_path / "run" / "a"), "command": "x", "seed": 0}}, tmp_path / "ckpt")
    weights = tmp_path / "ckpt" / "a" / "model.safetensors"
    before = load_file(str(weights))
    meta = {k: v for k, v in read_header(weights).items() if k != DIGEST_KEY}
    save_file(before, str(weights), metadata=meta)  # as packaged before the digest existed
    with pytest.raises(HwmError, match="does not match its manifest"):
        stamp(tmp_path / "ckpt")  # never stamps a file its manifest does not vouch for
    manifest = tmp_path / "ckpt" / "manifest.json"
    m = json.loads(manifest.read_text())
    m["components"]["a"]["files"]["model.safetensors"].update(
        sha256=hashlib.sha256(weights.read_bytes()).hexdigest(), bytes=weights.stat().st_size)
    manifest.write_text(json.dumps(m))
    assert stamp(tmp_path / "ckpt") == ["a/model.safetensors"] and stamp(tmp_path / "ckpt") == []
    verify(tmp_path / "ckpt")
    after = load_file(str(weights))
    assert DIGEST_KEY in read_header(weights) and all((before[k] == after[k]).all() for k in before)


def test_float16_packaging_the_same_weights_again_gives_the_same_bytes(tmp_path):
    """safetensors writes metadata in hash order, a new order for each file it writes; the packaged file sorts
    it, so that a rebuilt but unchanged component is byte for byte the file already committed."""
    from hwm.models.io import read_weights

    VisionEncoder(preset("micro")).save(tmp_path / "run" / "a")
    recipe = {"a": {"source": str(tmp_path / "run" / "a"), "command": "x", "seed": 0}}
    files = []
    for k in range(6):  # unsorted, six writes of two or more keys all in one order: about 1 in 250
        package(recipe, tmp_path / f"ckpt{k}", float16=True)
        files.append((tmp_path / f"ckpt{k}" / "a" / "model.safetensors").read_bytes())
    assert all(f == files[0] for f in files)
    n = int.from_bytes(files[0][:8], "little")
    meta = json.loads(files[0][8:8 + n])["__metadata__"]
    assert len(meta) >= 2 and list(meta) == sorted(meta)
    assert read_weights(tmp_path / "ckpt0" / "a")[1] == meta  # and it reads as before
    verify(tmp_path / "ckpt0")
