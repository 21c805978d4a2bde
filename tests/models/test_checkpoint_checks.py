"""What every load of a saved model checks about its files (hwm/models/integrity.py), on micro models saved
with the io helpers and on the shipped logical world model (read only)."""

from __future__ import annotations

import json
import logging
import os
import struct
from pathlib import Path

import pytest
import torch

from hwm.models import integrity
from hwm.models.encoder.configuration_encoder import preset
from hwm.models.encoder.modeling_encoder import VisionEncoder, load_frozen_encoder
from hwm.models.io import WEIGHTS_FILE, CheckpointError, read_weights

SHIPPED_LWM = Path(__file__).resolve().parents[2] / "checkpoints" / "tiny" / "lwm"


def _saved(folder: Path) -> Path:
    VisionEncoder(preset("micro")).save(folder)
    return folder


def _header_length(path: Path) -> int:
    return 8 + struct.unpack("<Q", path.read_bytes()[:8])[0]


def _flip(path: Path, offset: int) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 0xFF
    path.write_bytes(bytes(data))


def _one_line(err: pytest.ExceptionInfo) -> str:
    text = str(err.value)
    assert "\n" not in text
    return text


def test_a_saved_model_records_its_digest_and_loads(tmp_path):
    folder = _saved(tmp_path / "enc")
    _, meta = read_weights(folder)
    assert len(meta[integrity.DIGEST_KEY]) == 64
    load_frozen_encoder(folder)


def test_a_flipped_data_byte_is_caught_by_the_recorded_digest(tmp_path):
    folder = _saved(tmp_path / "enc")
    weights = folder / WEIGHTS_FILE
    _flip(weights, (_header_length(weights) + weights.stat().st_size) // 2)
    with pytest.raises(CheckpointError, match="do not match the sha256 recorded") as err:
        load_frozen_encoder(folder)
    assert str(weights) in _one_line(err)


@pytest.mark.parametrize("cut", ["half", "header"])
def test_a_truncated_weight_file_is_one_error_naming_it(tmp_path, cut):
    folder = _saved(tmp_path / "enc")
    weights = folder / WEIGHTS_FILE
    data = weights.read_bytes()
    weights.write_bytes(data[: len(data) // 2] if cut == "half" else data[:20])
    with pytest.raises(CheckpointError, match="truncated or corrupt") as err:
        load_frozen_encoder(folder)
    assert str(weights) in _one_line(err)


def test_a_flipped_header_byte_is_one_error_naming_the_file(tmp_path):
    folder = _saved(tmp_path / "enc")
    weights = folder / WEIGHTS_FILE
    _flip(weights, 8 + 2)  # inside the JSON header: it no longer parses
    with pytest.raises(CheckpointError) as err:
        load_frozen_encoder(folder)
    assert str(weights) in _one_line(err)


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_a_non_finite_weight_is_refused_at_load_naming_the_tensor(tmp_path, value):
    enc = VisionEncoder(preset("micro"))
    name, param = next((n, p) for n, p in enc.named_parameters() if p.dim() > 1)
    with torch.no_grad():
        param.view(-1)[3] = value
    enc.save(tmp_path / "enc")  # the digest is that of the bad weights: only the finite check catches them
    with pytest.raises(CheckpointError, match=f"tensor {name} holds 1 non-finite value") as err:
        load_frozen_encoder(tmp_path / "enc")
    _one_line(err)


def test_a_malformed_or_mistyped_config_is_one_error_naming_it(tmp_path):
    folder = _saved(tmp_path / "enc")
    cfg = folder / "config.json"
    good = cfg.read_text()
    cfg.write_text(good[:-5])
    with pytest.raises(CheckpointError, match="malformed JSON") as err:
        load_frozen_encoder(folder)
    assert str(cfg) in _one_line(err)
    cfg.write_text(json.dumps({**json.loads(good), "type": "vla"}))
    with pytest.raises(CheckpointError, match="expected 'encoder'"):
        load_frozen_encoder(folder)
    cfg.write_text(json.dumps({**json.loads(good), "derived": [1, 2]}))
    with pytest.raises(CheckpointError, match="derived section"):
        load_frozen_encoder(folder)


def test_a_missing_folder_is_named(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        load_frozen_encoder(tmp_path / "nope")
    with pytest.raises(CheckpointError, match="does not exist"):
        read_weights(tmp_path / "nope")


def test_weights_saved_before_the_digest_still_load(tmp_path):
    from safetensors.torch import load_file, save_file

    folder = _saved(tmp_path / "enc")
    weights = folder / WEIGHTS_FILE
    save_file(load_file(str(weights)), str(weights))  # no metadata, as older hwm versions wrote it
    load_frozen_encoder(folder)


def test_packaged_weights_without_a_manifest_or_digest_load_with_a_warning(tmp_path, caplog):
    from safetensors.torch import load_file, save_file

    folder = _saved(tmp_path / "enc")
    weights = folder / WEIGHTS_FILE
    save_file(load_file(str(weights)), str(weights), metadata={"hwm_stored_dtype": "float16 (tensors >= 1024)"})
    with caplog.at_level(logging.WARNING, logger="hwm.models.integrity"):
        load_frozen_encoder(folder)
    assert "cannot be checked" in caplog.text and str(weights) in caplog.text


def test_the_checks_of_an_unchanged_file_run_once_per_process(tmp_path, monkeypatch):
    folder = _saved(tmp_path / "enc")
    old = 1_600_000_000 * 10**9  # settled files only: one changed just now is checked every time
    for p in folder.iterdir():
        os.utime(p, ns=(old, old))
    calls = []
    real = integrity.tensors_digest
    monkeypatch.setattr(integrity, "tensors_digest", lambda t: calls.append(1) or real(t))
    load_frozen_encoder(folder)
    load_frozen_encoder(folder)
    assert len(calls) == 1
    _flip(folder / WEIGHTS_FILE, (folder / WEIGHTS_FILE).stat().st_size - 3)  # a change is checked again
    with pytest.raises(CheckpointError, match="do not match"):
        load_frozen_encoder(folder)


def test_a_nan_while_sampling_is_an_error_naming_the_model():
    from hwm.models.lwm.decode_lwm import NonFiniteOutput
    from hwm.models.lwm.modeling_lwm import LogicalWorldModel

    model = LogicalWorldModel.load(SHIPPED_LWM)
    with torch.no_grad():
        model.lm.model.norm.weight[0] = float("nan")  # after the load-time check: a NaN computed at run time
    with pytest.raises(NonFiniteOutput, match="not finite") as err:
        model.generate(["<state> (handempty) <propose>"], num_samples=2, temperature=1.0, max_new_tokens=4, seed=0)
    assert str(SHIPPED_LWM) in _one_line(err)
