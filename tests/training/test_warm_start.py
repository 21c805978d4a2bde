"""Warm starts from several policies with explicit rules (hwm/training/vla.py)."""

import pytest
import torch

from hwm.configs import coerce
from hwm.data.normalize import Normalizer
from hwm.models.io import CheckpointError
from hwm.models.vla.configuration_vla import (
    INFERENCE_PRESETS,
    TRAINING_PRESETS,
    VlaDerived,
    VlaTrainingConfig,
    preset,
)
from hwm.models.vla.modeling_vla import GuidedVLA
from hwm.models.vla.policy_vla import save_policy
from hwm.training.vla import init_sources, vocab_source, warm_start

DERIVED = VlaDerived(vocab=["pick", "butter_1", "table"], goal_dim=24, goal_tokens=16)
GOAL = ["goal.", "goal_proj.", "goal_pos"]


def _net(variant: str, seed: int) -> GuidedVLA:
    torch.manual_seed(seed)
    return GuidedVLA(preset("micro", variant=variant), DERIVED)


def _save(folder, model) -> str:
    norm = Normalizer({"observation.state": {"mean": [0.0] * 5, "std": [1.0] * 5},
                       "action": {"q01": [-1.0] * 5, "q99": [1.0] * 5}},
                      {"observation.state": "mean_std", "action": "quantile"})
    save_policy(folder, model, norm, TRAINING_PRESETS["micro"], INFERENCE_PRESETS["micro"])
    return str(folder)


def test_a_list_of_sources_takes_only_the_named_prefixes_from_a_later_source(tmp_path):
    logic, old_hwm = _net("logic", 1), _net("hwm", 2)
    a, b = _save(tmp_path / "logic", logic), _save(tmp_path / "hwm", old_hwm)
    merged = _net("hwm", 3)
    fresh = {k: v.clone() for k, v in merged.state_dict().items()}
    # Every tensor from the hwm policy, then the logic policy's over it, except the goal expert: the rule
    # replaces a hand merge of the goal expert of one policy with the rest of another.
    n = warm_start(merged, [{"path": b}, {"path": a}, {"path": b, "only": GOAL}])
    sd = merged.state_dict()
    assert n == len(sd)
    goal = [k for k in sd if k.startswith(tuple(GOAL))]
    assert goal and all(torch.equal(sd[k], old_hwm.state_dict()[k]) for k in goal)
    rest = [k for k in sd if k not in goal]
    assert all(torch.equal(sd[k], logic.state_dict()[k]) for k in rest)
    assert not torch.equal(sd["goal_pos"], fresh["goal_pos"])


def test_only_with_a_prefix_no_tensor_has_is_an_error_and_the_string_form_still_works(tmp_path):
    a = _save(tmp_path / "logic", _net("logic", 1))
    with pytest.raises(CheckpointError, match="starts with"):
        warm_start(_net("hwm", 0), [{"path": a, "only": ["goal."]}])  # a logic policy has no goal expert
    with pytest.raises(CheckpointError, match="unknown keys"):
        init_sources([{"path": a, "prefixes": ["goal."]}])
    with pytest.raises(CheckpointError, match="non-empty list"):
        init_sources([{"path": a, "only": []}])
    assert [s.path for s in init_sources(f"{a}+{a}")] == [a, a]
    assert warm_start(_net("logic", 0), f"{a}+{a}") == len(_net("logic", 0).state_dict())


def test_the_vocabulary_comes_from_the_last_whole_source_and_the_field_takes_a_list():
    rules = [{"path": "A"}, {"path": "B", "only": GOAL}]
    assert vocab_source(rules) == "A" and vocab_source("A+B") == "B"
    assert coerce(VlaTrainingConfig, "init_from", rules) == rules
    assert coerce(VlaTrainingConfig, "init_from", "A+B") == "A+B"
