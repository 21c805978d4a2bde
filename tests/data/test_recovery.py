"""DAgger-style recovery data: the expert takes over from states a policy produced."""

import numpy as np
import pytest
import torch

from hwm.data.lerobot_format import DatasetReader
from hwm.data.normalize import Normalizer
from hwm.errors import HwmError
from hwm.models.vla.configuration_vla import INFERENCE_PRESETS, TRAINING_PRESETS, VlaDerived, preset
from hwm.models.vla.modeling_vla import GuidedVLA
from hwm.models.vla.policy_vla import save_policy
from hwm.models.vla.text_vla import build_vocab, suite_texts
from hwm.seeds import TEST

NORM = Normalizer({"observation.state": {"mean": [0.0] * 5, "std": [1.0] * 5},
                   "action": {"q01": [-1.0] * 5, "q99": [1.0] * 5}},
                  {"observation.state": "mean_std", "action": "quantile"})


LOADER = "hwm.models.vla.policy_vla:load_for_recovery"


def _policy(folder, variant="logic"):
    torch.manual_seed(0)
    kw = {"goal_dim": 32, "goal_tokens": 16} if variant == "hwm" else {}  # the micro encoder's
    model = GuidedVLA(preset("micro", variant=variant), VlaDerived(vocab=build_vocab(suite_texts()), **kw)).eval()
    save_policy(folder, model, NORM, TRAINING_PRESETS["micro"], INFERENCE_PRESETS["micro"])
    return str(folder)


def test_recovery_dataset_from_an_untrained_policy(tmp_path):
    """An untrained policy never grasps: the expert takes over and its grasp is what gets recorded."""
    from hwm.data.generate import annotate
    from hwm.data.recovery import RecoveryJob, generate_recovery, takeover_counts

    job = RecoveryJob(out=str(tmp_path / "rec"), policy=_policy(tmp_path / "p"), policy_loader=LOADER, episodes=2,
                      seed_start=TEST.start, cases=[["short/pick_tomato_sauce", 0], ["short/butter_in_basket", 0]],
                      policy_steps=6, rewind_range=[2, 3], image_size=32)
    info = generate_recovery(job, workers=1)
    assert info["total_episodes"] == 2
    kinds = takeover_counts(job.out)
    assert sum(kinds.values()) == 2 and set(kinds) <= {"miss", "stuck", "fallback"}
    reader = DatasetReader(job.out)
    for ep in range(2):
        meta = reader.episodes[ep]["hwm"]
        assert meta["success"] and meta["recovery"]["takeover_step"] in (6, *range(1, 7))
        done = np.asarray(reader.column(ep, "logic.subtask_done"))
        assert not done[0] and done[-1]  # negatives before the grasp, positives after it
        assert len(set(reader.column(ep, "logic.action"))) == 1  # one step: the grasp
    assert annotate(job.out)["skipped_recovery_episodes"] == [0, 1]  # not replayable from a reset


def test_a_goal_conditioned_policy_needs_its_encoder(tmp_path):
    from hwm.data.recovery import RecoveryJob, generate_recovery

    def job(**kw):
        return RecoveryJob(out=str(tmp_path / "rec"), policy=_policy(tmp_path / "h", "hwm"), episodes=1,
                           seed_start=TEST.start, policy_loader=LOADER, **kw)

    with pytest.raises(HwmError, match="needs the frozen encoder"):
        generate_recovery(job(), workers=1)
    with pytest.raises(HwmError, match="nowhere"):
        generate_recovery(job(encoder=str(tmp_path / "nowhere")), workers=1)
    with pytest.raises(HwmError, match="module:function"):
        generate_recovery(RecoveryJob(out=str(tmp_path / "rec"), policy="p", episodes=1, seed_start=TEST.start),
                          workers=1)


def test_an_hwm_policy_runs_with_the_true_goal_of_the_step(tmp_path, monkeypatch):
    """The H-WM policy gets f_goal = phi(the expert's result of the step from the same state), and the
    expert's look-ahead leaves the simulator where it was."""
    from hwm.data import recovery as recovery_vla
    from hwm.data.recovery import RecoveryJob, generate_recovery
    from hwm.models.encoder import VisionEncoder
    from hwm.models.encoder import preset as enc_preset

    VisionEncoder(enc_preset("micro")).save(tmp_path / "enc")
    goals, starts = [], []
    real_true_goal = recovery_vla.true_goal

    def spy(env, policy, action):
        before = env.unwrapped.data.qpos.copy()
        goal = real_true_goal(env, policy, action)
        np.testing.assert_array_equal(env.unwrapped.data.qpos, before)  # restored after the look-ahead
        goals.append(goal), starts.append(env.unwrapped.observation()["observation.images.agentview"])
        return goal

    monkeypatch.setattr(recovery_vla, "true_goal", spy)
    job = RecoveryJob(out=str(tmp_path / "rec"), policy=_policy(tmp_path / "h", "hwm"), policy_loader=LOADER,
                      episodes=1,
                      seed_start=TEST.start, cases=[["short/pick_tomato_sauce", 0]], policy_steps=4,
                      rewind_range=[1, 2], image_size=32, encoder=str(tmp_path / "enc"))
    assert generate_recovery(job, workers=1)["total_episodes"] == 1
    policy = recovery_vla.load_policy(job)
    assert len(goals) == 1 and goals[0].shape == (16, 32)
    # the goal is the step's result, not the image it starts from
    assert not torch.allclose(goals[0], policy.goal_from_image(starts[0]))


def test_policy_prefix_falls_back_to_the_expert_when_the_policy_fails_the_step_before(tmp_path):
    """An untrained policy cannot put the first object away: the grasp then starts from the expert's prefix,
    and the episode still records the grasp the runtime would need (the second pick of loho/t1)."""
    from hwm.data.recovery import RecoveryJob, generate_recovery

    job = RecoveryJob(out=str(tmp_path / "rec"), policy=_policy(tmp_path / "p"), policy_loader=LOADER, episodes=1,
                      seed_start=TEST.start, cases=[["loho/t1", 2]], policy_steps=4, rewind_range=[1, 2],
                      image_size=32, policy_prefix=True, prefix_steps=4)
    generate_recovery(job, workers=1)
    reader = DatasetReader(job.out)
    meta = reader.episodes[0]["hwm"]
    assert meta["recovery"]["prefix"] == "expert" and meta["recovery"]["plan_step"] == 2
    assert set(reader.column(0, "logic.action")) == {"(pick chocolate_pudding_1 table)"}
    assert meta["success"]


def test_cases_name_reference_plan_steps_and_bad_ones_are_refused():
    from hwm.data.recovery import parse_cases

    assert parse_cases(["loho/t1:4", "short/close_drawer:0"]) == [("loho/t1", 4), ("short/close_drawer", 0)]
    with pytest.raises(HwmError, match="reference plan has 5 steps"):
        parse_cases(["loho/t1:5"])
    with pytest.raises(HwmError, match="expected TASK:STEP"):
        parse_cases(["loho/t1"])


def test_a_close_drawer_case_is_never_a_missed_grasp(tmp_path):
    """Closed, empty fingers on a close-drawer step are no grasp failure: the takeover is stuck (or mid)."""
    from hwm.data.recovery import RecoveryJob, generate_recovery, takeover_counts

    job = RecoveryJob(out=str(tmp_path / "rec"), policy=_policy(tmp_path / "p"), policy_loader=LOADER, episodes=1,
                      seed_start=TEST.start, cases=[["short/close_drawer", 0]], policy_steps=5,
                      rewind_range=[1, 2], image_size=32)
    generate_recovery(job, workers=1)
    assert set(takeover_counts(job.out)) <= {"stuck", "mid", "start", "fallback"}
    reader = DatasetReader(job.out)
    assert set(reader.column(0, "logic.action")) == {"(close-drawer drawer_1)"}
    assert reader.episodes[0]["hwm"]["success"]


class _LetGoPolicy:
    """Holds still for ``hold`` steps, then opens the fingers: a place released wherever it happens to be."""

    def __init__(self, hold: int):

        self.hold, self.t = hold, 0
        self.uses_goal = False

    def reset(self, seed=None):
        self.t = 0

    def set_command(self, target):
        pass

    def step(self, obs, text, goal, instruction=None):
        from types import SimpleNamespace

        self.t += 1
        grip = 1.0 if self.t <= self.hold else -1.0
        return SimpleNamespace(action=np.array([0, 0, 0, 0, grip], np.float32), done_prob=0.0)


def test_a_place_released_off_target_is_rewound_to_before_the_release(tmp_path, monkeypatch):
    """The policy drops the tray object above the table: the expert restarts from a moment the object was still
    held, before the release, and carries it onto the tray (the expert keeps squeezing what it takes over)."""
    from hwm.data import recovery as recovery_vla
    from hwm.data.recovery import RecoveryJob, record_recovery

    policy_dir = _policy(tmp_path / "p")
    monkeypatch.setitem(recovery_vla._POLICIES, policy_dir, _LetGoPolicy(hold=12))
    job = RecoveryJob(out=str(tmp_path / "rec"), policy=policy_dir, policy_loader=LOADER, episodes=1,
                      seed_start=TEST.start,
                      cases=[["short/cream_cheese_on_tray", 1]], policy_steps=60, release_rewind=[5, 6],
                      image_size=32)
    ep = record_recovery(job, 0)
    rec = ep.meta["recovery"]
    assert rec["kind"] == "drop" and rec["prefix"] == "expert"
    assert rec["takeover_step"] <= 12 - 5 and rec["takeover_step"] % 5 == 0  # a held moment before the release
    assert ep.meta["success"], ep.meta["reason"]


def test_the_job_runs_the_policy_with_the_inference_settings_it_names(tmp_path):
    # A recipe passes its policy stage's own settings, so a packaged copy that sets others runs as trained.
    from hwm.data.recovery import RecoveryJob, load_policy

    folder = _policy(tmp_path / "p")
    job = RecoveryJob(out=str(tmp_path / "rec"), policy=folder, policy_loader=LOADER, episodes=1,
                      seed_start=TEST.start, inference={"n_action_steps": 1})
    assert INFERENCE_PRESETS["micro"].n_action_steps != 1
    assert load_policy(job).inference.n_action_steps == 1
    with pytest.raises(HwmError, match="not inference settings"):
        load_policy(RecoveryJob(out=str(tmp_path / "rec"), policy=str(tmp_path / "p") + "/", policy_loader=LOADER,
                                episodes=1, seed_start=TEST.start, inference={"chunk_size": 3}))
