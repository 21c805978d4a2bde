import gymnasium as gym
import numpy as np

import hwm.sim  # noqa: F401
from hwm.models.encoder.configuration_encoder import preset
from hwm.models.encoder.modeling_encoder import VisionEncoder
from hwm.runtime.learned import TrueSubgoal


def test_true_subgoal_runs_the_expert_in_a_twin_and_leaves_the_episode_untouched(tmp_path):
    VisionEncoder(preset("micro")).save(tmp_path / "enc")
    env = gym.make("hwm/Tabletop-v0", task="short/alphabet_soup_in_basket", image_size=32)
    obs, _ = env.reset(seed=9_000_010)
    u = env.unwrapped
    before_state, before_qpos = u.logical_state, u.data.qpos.copy()
    action = u.reference_plan[0]  # pick
    oracle = TrueSubgoal(tmp_path / "enc")
    img = oracle.image(env, action)
    twin = next(iter(oracle._twins.values()))
    assert action.effect_holds(twin.logical_state)  # the twin did the step
    assert u.logical_state == before_state and np.array_equal(u.data.qpos, before_qpos)
    assert not np.array_equal(img, obs["observation.images.agentview"])
    tokens = oracle.predict(obs, "", None, env, action)
    assert tokens.shape == (oracle.encoder.num_tokens, oracle.encoder.dim)
    env.close()
