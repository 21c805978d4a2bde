import pytest

from hwm.errors import HwmError
from hwm.models.encoder.configuration_encoder import preset
from hwm.models.encoder.modeling_encoder import VisionEncoder
from hwm.runtime.checkpoints import package, verify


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
