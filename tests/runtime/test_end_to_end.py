"""The whole loop with micro components (random weights): the point is that it runs and logs, not
that it succeeds."""

import json

import numpy as np
import pytest

from hwm.data.normalize import Normalizer, compute_stats
from hwm.errors import HwmError
from hwm.evaluation.harness import BenchmarkConfig, run_benchmark

TASK = "short/alphabet_soup_in_basket"  # two steps


@pytest.fixture(scope="module")
def micro_checkpoints(tmp_path_factory):
    from hwm.models.encoder.configuration_encoder import preset as enc_preset
    from hwm.models.encoder.modeling_encoder import VisionEncoder
    from hwm.models.lwm.configuration_lwm import preset as lwm_preset
    from hwm.models.lwm.modeling_lwm import LogicalWorldModel
    from hwm.models.lwm.tokenizer_lwm import object_vocabulary, train_tokenizer
    from hwm.models.state.configuration_state import preset as state_preset
    from hwm.models.state.modeling_state import StateClassifier
    from hwm.models.vla.configuration_vla import INFERENCE_PRESETS, TRAINING_PRESETS, VlaDerived
    from hwm.models.vla.configuration_vla import preset as vla_preset
    from hwm.models.vla.modeling_vla import GuidedVLA
    from hwm.models.vla.policy_vla import save_policy
    from hwm.models.vla.text_vla import build_vocab, suite_texts
    from hwm.models.vwm.configuration_vwm import config_parts as vwm_parts
    from hwm.models.vwm.configuration_vwm import preset as vwm_preset
    from hwm.models.vwm.modeling_vwm import VisualWorldModel

    root = tmp_path_factory.mktemp("ckpt")
    enc = VisionEncoder(enc_preset("micro"))
    enc.save(root / "encoder")
    StateClassifier(state_preset("micro", encoder_path=str(root / "encoder")), feature_dim=enc.dim,
                    feature_tokens=enc.num_tokens).save(root / "state-estimator")
    VisualWorldModel(vwm_preset("micro"), feature_dim=enc.dim, feature_tokens=enc.num_tokens,
                     inference=vwm_parts("micro")["inference"]).save(root / "vwm")
    tok = train_tokenizer(["<state> (handempty) <propose> because: action: add: del: missing: | verdict: ok"],
                          object_vocabulary())
    LogicalWorldModel(lwm_preset("micro"), tok).save(root / "lwm")
    rng = np.random.default_rng(0)
    norm = Normalizer({"observation.state": compute_stats(rng.normal(size=(50, 5))),
                       "action": compute_stats(rng.uniform(-1, 1, size=(50, 5)))},
                      {"observation.state": "mean_std", "action": "quantile"})
    derived = VlaDerived(vocab=build_vocab(suite_texts()), goal_dim=enc.dim, goal_tokens=enc.num_tokens,
                         encoder_path=str(root / "encoder"))
    save_policy(root / "vla-hwm", GuidedVLA(vla_preset("micro", variant="hwm"), derived), norm,
                TRAINING_PRESETS["micro"], INFERENCE_PRESETS["micro"])
    return root


def test_hwm_and_oracle_rows_run_end_to_end_and_log(micro_checkpoints, tmp_path):
    cfg = BenchmarkConfig(["oracle-plan", "hwm"], [TASK], episodes=1, workers=1, videos=1,
                          checkpoints=str(micro_checkpoints), options={"subtask_steps": 4, "completion_threshold": 1.0})
    results = run_benchmark(cfg, tmp_path)
    assert set(results["methods"]) == {"oracle-plan", "hwm"}
    ep = tmp_path / "episodes" / "oracle-plan" / TASK.replace("/", "_")
    trace = [json.loads(line) for line in (ep / f"{cfg.first_seed}.jsonl").open()]
    subtasks = [e for e in trace if e["event"] == "subtask"]
    assert len(subtasks) == 2  # the classical plan's two steps, 4 control steps each
    assert all(len(s["done_probs"]) == 4 and all(0.0 <= p <= 1.0 for p in s["done_probs"]) for s in subtasks)
    assert (ep / f"{cfg.first_seed}.mp4").stat().st_size > 0
    hwm_trace = tmp_path / "episodes" / "hwm" / TASK.replace("/", "_") / f"{cfg.first_seed}.jsonl"
    events = [json.loads(line)["event"] for line in hwm_trace.open()]
    assert events[:2] == ["estimate", "plan"] and events[-1] == "result"


def test_an_episode_depends_on_its_seed_only_not_on_the_episodes_run_before(micro_checkpoints):
    """Workers reuse one method across episodes: the policy's sampling noise must restart per episode,
    or a result depends on the worker count and the order of the jobs."""
    import gymnasium as gym

    import hwm.sim  # noqa: F401
    from hwm.runtime.controller import run_episode
    from hwm.runtime.methods import build_method

    def states(method, seed):
        seen = []
        run_episode(env, method, seed, on_frame=lambda obs, text: seen.append(obs["observation.state"].copy()))
        return np.stack(seen)

    env = gym.make("hwm/Tabletop-v0", task=TASK, image_size=32)
    opts = {"subtask_steps": 6, "completion_threshold": 1.0}  # the head never fires: it must exceed 1
    reused = build_method("oracle-plan", str(micro_checkpoints), **opts)
    states(reused, 2_000_001)  # another episode first
    after_another = states(reused, 2_000_000)
    alone = states(build_method("oracle-plan", str(micro_checkpoints), **opts), 2_000_000)
    env.close()
    assert after_another.shape == alone.shape == (12, 5)
    np.testing.assert_array_equal(after_another, alone)


def test_the_lwm_planner_draws_each_episode_from_its_own_seed(micro_checkpoints):
    """One fixed sampling seed would give every episode from the same state the same plan draw."""
    from hwm.models.lwm.search_lwm import SearchConfig
    from hwm.runtime.methods import RUNTIME_BEST_OF, RUNTIME_PROPOSALS, build_method

    planner = build_method("hwm", str(micro_checkpoints)).planner
    assert planner.cfg.best_of == RUNTIME_BEST_OF and planner.cfg.proposals == RUNTIME_PROPOSALS
    assert SearchConfig().proposals == RUNTIME_PROPOSALS  # the runtime plans with the search's default
    planner.begin_episode(5)
    first = planner.cfg.seed
    planner.begin_episode(6)
    assert planner.cfg.seed == first + 1
    planner.begin_episode(5)
    assert planner.cfg.seed == first == planner.base.seed + 5
    assert build_method("hwm", str(micro_checkpoints), best_of=1).planner.cfg.best_of == 1
    assert build_method("hwm", str(micro_checkpoints), proposals=4).planner.cfg.proposals == 4


def test_method_options_reach_the_policy_and_unknown_ones_are_refused(micro_checkpoints):
    import dataclasses

    from hwm.models.vla.configuration_vla import VlaInferenceConfig
    from hwm.runtime.methods import POLICY_KEYS, build_method

    assert set(POLICY_KEYS) == {f.name for f in dataclasses.fields(VlaInferenceConfig)}
    policy = build_method("oracle-plan", str(micro_checkpoints), n_action_steps=1).policy.policy
    assert policy.inference.n_action_steps == 1
    with pytest.raises(HwmError, match="unknown method option"):
        build_method("hwm", str(micro_checkpoints), subtask_step=300)  # a typo is an error, not ignored
    with pytest.raises(HwmError, match=r"VlaInferenceConfig\.n_action_steps must be >= 1"):
        build_method("oracle-plan", str(micro_checkpoints), n_action_steps=0)


def test_hwm_retry_is_hwm_with_retries_from_the_first_pose(micro_checkpoints):
    from hwm.runtime.methods import RUNTIME_RETRY, build_method

    plain, retry = build_method("hwm", str(micro_checkpoints)), build_method("hwm-retry", str(micro_checkpoints))
    assert plain.retry_after == 0 and retry.name == "hwm-retry"
    assert (retry.retry_after, retry.retry_from) == (RUNTIME_RETRY["retry_after"], RUNTIME_RETRY["retry_from"])
    assert build_method("hwm-retry", str(micro_checkpoints), retry_after=50).retry_after == 50  # --set overrides


def test_hwm_fast_is_hwm_with_a_compiled_policy_fewer_euler_steps_and_one_search(micro_checkpoints):
    from hwm.runtime.methods import RUNTIME_FAST, build_method

    plain, fast = build_method("hwm", str(micro_checkpoints)), build_method("hwm-fast", str(micro_checkpoints))
    assert fast.name == "hwm-fast" and not plain.policy.policy.inference.compile
    policy = fast.policy.policy
    assert policy.inference.compile and policy.model._compiled is not None  # compiled lazily, at the first chunk
    assert policy.inference.num_denoise_steps == RUNTIME_FAST["num_denoise_steps"]
    assert (fast.planner.base.best_of, plain.planner.base.best_of) == (1, 3)
    slow = build_method("hwm-fast", str(micro_checkpoints), compile=False)  # --set overrides
    assert slow.policy.policy.model._compiled is None
