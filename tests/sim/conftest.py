import pytest

import hwm.sim  # noqa: F401  (GL backend and env registration before mujoco loads)
from hwm.seeds import TEST
from hwm.sim.env import TabletopEnv

SEED = TEST.start


@pytest.fixture(scope="module")
def basket_env():
    env = TabletopEnv("short/butter_in_basket", cameras=())
    env.reset(seed=SEED)
    yield env
    env.close()


@pytest.fixture(scope="module")
def cabinet_env():
    env = TabletopEnv("loho/t1", cameras=())
    env.reset(seed=SEED)
    yield env
    env.close()


@pytest.fixture(scope="module")
def tray_env():
    env = TabletopEnv("loho/t3", cameras=())
    env.reset(seed=SEED)
    yield env
    env.close()
