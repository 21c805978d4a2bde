"""A packaged checkpoints folder is verified wherever a component loads: `hwm plan --model`, the methods of the
benchmark and demo, and training warm starts; a folder without a manifest still gets the checks of every load.
Everything works on copies (checkpoints/ is never written)."""

from __future__ import annotations

import json
import shutil
import struct
from pathlib import Path

import pytest

from hwm.cli import main
from hwm.errors import HwmError
from hwm.models import integrity
from hwm.models.io import WEIGHTS_FILE, CheckpointError
from hwm.models.lwm.modeling_lwm import LogicalWorldModel
from hwm.runtime.checkpoints import MANIFEST, open_checkpoints, verify
from hwm.runtime.methods import build_method

TINY = Path(__file__).resolve().parents[2] / "checkpoints" / "tiny"


@pytest.fixture
def packaged(tmp_path) -> Path:
    """A packaged folder holding the shipped lwm and the whole shipped manifest (file times kept)."""
    root = tmp_path / "ckpt"
    shutil.copytree(TINY / "lwm", root / "lwm")
    shutil.copy2(TINY / MANIFEST, root / MANIFEST)
    return root


def _flip_data_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    start = 8 + struct.unpack("<Q", data[:8])[0]
    data[(start + len(data)) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def _plan(model: Path, capsys) -> tuple[int, str]:
    capsys.readouterr()
    rc = main(["plan", "--task", "loho/t1", "--model", str(model), "--quiet", "--threads", "1"])
    return rc, capsys.readouterr().err


def test_the_shipped_checkpoints_verify_and_load():
    manifest = open_checkpoints(TINY, components=["lwm", "encoder"])
    assert manifest is not None and "vla-hwm" in manifest["components"]
    assert verify(TINY)["total_mb"] < 50
    model = LogicalWorldModel.load(TINY / "lwm")
    assert model.source == str(TINY / "lwm")


def test_a_flipped_byte_in_a_packaged_lwm_is_named_by_the_library_and_by_plan(packaged, capsys):
    weights = packaged / "lwm" / WEIGHTS_FILE
    _flip_data_byte(weights)
    with pytest.raises(CheckpointError, match="does not match its sha256") as err:
        LogicalWorldModel.load(packaged / "lwm")
    assert str(weights) in str(err.value) and str(packaged / MANIFEST) in str(err.value)
    with pytest.raises(HwmError, match="lwm/model.safetensors"):
        open_checkpoints(packaged, components=["lwm"])
    rc, stderr = _plan(packaged / "lwm", capsys)
    assert rc == 2 and str(weights) in stderr and len(stderr.strip().splitlines()) == 1
    with pytest.raises(HwmError, match="lwm/model.safetensors"):
        build_method("lwm-expert", packaged, state="true")


def test_without_the_manifest_a_flipped_byte_is_caught_by_the_weights_own_digest(packaged, tmp_path, capsys):
    # The shipped files predate the digest: a folder saved by this hwm records one.
    LogicalWorldModel.load(packaged / "lwm").save(tmp_path / "lwm")
    LogicalWorldModel.load(tmp_path / "lwm")
    weights = tmp_path / "lwm" / WEIGHTS_FILE
    _flip_data_byte(weights)
    with pytest.raises(CheckpointError, match="do not match the sha256 recorded") as err:
        LogicalWorldModel.load(tmp_path / "lwm")
    assert str(weights) in str(err.value)
    rc, stderr = _plan(tmp_path / "lwm", capsys)
    assert rc == 2 and str(weights) in stderr and len(stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("manifest", [True, False])
def test_a_truncated_weight_file_is_named(packaged, manifest, capsys):
    if not manifest:
        (packaged / MANIFEST).unlink()
    weights = packaged / "lwm" / WEIGHTS_FILE
    weights.write_bytes(weights.read_bytes()[:-1000])
    with pytest.raises(CheckpointError, match="sha256" if manifest else "truncated or corrupt") as err:
        LogicalWorldModel.load(packaged / "lwm")
    assert str(weights) in str(err.value)
    rc, stderr = _plan(packaged / "lwm", capsys)
    assert rc == 2 and str(weights) in stderr


def test_a_malformed_manifest_is_one_line_naming_it_everywhere(packaged, capsys):
    path = packaged / MANIFEST
    path.write_text(path.read_text()[:-7])
    for load in (lambda: LogicalWorldModel.load(packaged / "lwm"), lambda: open_checkpoints(packaged),
                 lambda: verify(packaged), lambda: build_method("lwm-expert", packaged, state="true")):
        with pytest.raises(HwmError, match="malformed JSON") as err:
            load()
        assert str(path) in str(err.value) and "\n" not in str(err.value)
    rc, stderr = _plan(packaged / "lwm", capsys)
    assert rc == 2 and len(stderr.strip().splitlines()) == 1 and "Traceback" not in stderr
    path.write_text(json.dumps({"components": {"lwm": {"files": []}}}))
    with pytest.raises(HwmError, match="'lwm' has no valid"):
        open_checkpoints(packaged)


def test_a_missing_checkpoints_folder_is_an_error_not_a_fallback(tmp_path):
    with pytest.raises(HwmError, match="does not exist"):
        build_method("hwm", tmp_path / "nope")
    with pytest.raises(HwmError, match="does not exist"):
        open_checkpoints(tmp_path / "nope")
    with pytest.raises(HwmError, match="lists no component 'nope'"):
        open_checkpoints(TINY, components=["nope"])


def test_a_packaged_component_is_hashed_once_per_process(packaged, monkeypatch):
    calls: list[str] = []
    real = integrity._hash_file
    monkeypatch.setattr(integrity, "_hash_file", lambda p: calls.append(p.name) or real(p))
    LogicalWorldModel.load(packaged / "lwm")
    listed = json.loads((packaged / MANIFEST).read_text())["components"]["lwm"]["files"]
    assert sorted(calls) == sorted(listed)
    LogicalWorldModel.load(packaged / "lwm")
    assert len(calls) == len(listed)


def _micro_policy(folder: Path) -> Path:
    from hwm.data.normalize import Normalizer
    from hwm.models.vla.configuration_vla import INFERENCE_PRESETS, TRAINING_PRESETS, VlaDerived, preset
    from hwm.models.vla.modeling_vla import GuidedVLA
    from hwm.models.vla.policy_vla import save_policy
    from hwm.models.vla.text_vla import build_vocab, suite_texts

    unit = Normalizer({"observation.state": {"mean": [0.0] * 5, "std": [1.0] * 5},
                       "action": {"q01": [-1.0] * 5, "q99": [1.0] * 5}},
                      {"observation.state": "mean_std", "action": "quantile"})
    policy = GuidedVLA(preset("micro", variant="logic"), VlaDerived(vocab=build_vocab(suite_texts())))
    save_policy(folder, policy, unit, TRAINING_PRESETS["micro"], INFERENCE_PRESETS["micro"])
    return folder


def test_a_warm_start_from_a_corrupted_folder_is_refused(tmp_path):
    from hwm.models.vla.configuration_vla import VlaDerived, preset
    from hwm.models.vla.modeling_vla import GuidedVLA
    from hwm.models.vla.text_vla import build_vocab, suite_texts
    from hwm.training.package import package
    from hwm.training.vla import _init_vocab, warm_start

    source = _micro_policy(tmp_path / "run" / "vla")
    package({"vla": {"source": str(source), "command": "hwm train vla ...", "seed": 0}}, tmp_path / "ckpt")
    model = GuidedVLA(preset("micro", variant="logic"), VlaDerived(vocab=build_vocab(suite_texts())))
    assert warm_start(model, tmp_path / "ckpt" / "vla") > 0
    for folder in (source, tmp_path / "ckpt" / "vla"):  # no manifest: the digest; packaged: the manifest
        _flip_data_byte(folder / WEIGHTS_FILE)
        with pytest.raises(CheckpointError, match="init_from: .*model.safetensors"):
            warm_start(model, folder)
    cfg = tmp_path / "ckpt" / "vla" / "config.json"
    cfg.write_text(cfg.read_text() + " ")
    with pytest.raises(CheckpointError, match="config.json does not match its sha256"):
        _init_vocab(tmp_path / "ckpt" / "vla")
    with pytest.raises(CheckpointError, match="does not exist"):
        _init_vocab(tmp_path / "nope")
