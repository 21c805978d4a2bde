"""Without the LIBERO extra: `import hwm` never needs it, and building the env says how to install it in one line."""

import subprocess
import sys

import gymnasium as gym
import pytest

import hwm.sim.libero  # noqa: F401  (registers hwm/Libero-v0)
from hwm.sim.libero.suite import LiberoMissing, libero_available


def test_importing_hwm_and_the_backend_never_imports_libero():
    code = ("import sys, hwm, hwm.sim, hwm.sim.libero, hwm.sim.libero.suite; "
            "sys.exit(any(m in sys.modules for m in ('libero', 'robosuite')))")
    assert subprocess.run([sys.executable, "-c", code], timeout=120).returncode == 0


@pytest.mark.skipif(libero_available(), reason="the LIBERO extra is installed here")
def test_a_missing_extra_is_one_line_with_the_install_command():
    with pytest.raises(LiberoMissing) as err:
        gym.make("hwm/Libero-v0", task="libero-loho/t1")
    message = str(err.value)
    assert "\n" not in message
    assert "make setup-libero" in message and "pip install -e '.[libero]'" in message
