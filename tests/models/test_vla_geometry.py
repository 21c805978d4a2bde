import numpy as np
import pytest
import torch

from hwm.errors import HwmError
from hwm.models.vla.configuration_vla import VlaDerived, preset
from hwm.models.vla.geometry_vla import FEATURES, target_features
from hwm.models.vla.modeling_vla import GuidedVLA
from hwm.models.vla.text_vla import build_vocab, suite_texts
from hwm.sim.env import camera_geometry, camera_projector

CAMS = ["observation.images.agentview", "observation.images.wrist"]
TASK = "short/pick_tomato_sauce"


def test_the_rays_of_a_points_true_image_positions_meet_at_the_point():
    geometry = camera_geometry(TASK, CAMS)
    assert geometry[CAMS[1]]["gripper"] and not geometry[CAMS[0]]["gripper"]
    projectors = [camera_projector(TASK, c) for c in CAMS]
    rng = np.random.default_rng(0)
    n = 16
    q = np.c_[rng.uniform(-0.2, 0.2, (n, 2)), rng.uniform(0.08, 0.3, n), rng.uniform(-3, 3, n), np.full(n, 0.05)]
    # a point below the wrist camera, near where it looks (about 2-10 cm in front of the TCP, below it)
    points = q[:, :3] + np.c_[rng.uniform(-0.04, 0.04, (n, 2)), -rng.uniform(0.02, 0.07, n)]
    uv = np.stack([np.stack([p(points[i:i + 1], q[i:i + 1])[0] for i in range(n)]) for p in projectors], 1)
    seen = (np.abs(uv) < 1).all((1, 2))
    assert seen.sum() >= 8  # most of these points are in both images
    feats = target_features(geometry, CAMS, torch.as_tensor(uv[seen], dtype=torch.float32),
                            torch.as_tensor(q[seen, :4], dtype=torch.float32), scale=0.1)
    assert feats.shape == (seen.sum(), FEATURES)
    np.testing.assert_allclose(feats[:, :3].numpy() * 0.1, (points - q[:, :3])[seen], atol=2e-4)
    assert feats[:, 3].abs().max() < 1e-2  # the rays meet: gap ~ 0
    wrong = uv[seen].copy()
    wrong[:, 0] += 0.3  # the agent-view keypoint elsewhere: the rays no longer meet
    gap = target_features(geometry, CAMS, torch.as_tensor(wrong, dtype=torch.float32),
                          torch.as_tensor(q[seen, :4], dtype=torch.float32), scale=0.1)[:, 3]
    assert (gap > 0.1).all()  # > 1 cm apart


def test_a_triangulating_policy_reads_the_pose_and_needs_its_cameras_geometry():
    vocab = build_vocab(suite_texts())
    cfg = preset("micro", variant="logic", triangulate_target=True)
    assert cfg.state_input_dim == cfg.state_dim + FEATURES
    torch.manual_seed(0)
    with pytest.raises(HwmError, match="camera geometry"):
        GuidedVLA(cfg, VlaDerived(vocab=vocab)).eval().completion_logit(_batch(cfg, vocab))
    model = GuidedVLA(cfg, VlaDerived(vocab=vocab, camera_geometry=camera_geometry(TASK, CAMS))).eval()
    batch = _batch(cfg, vocab)
    a = model.completion_logit(batch)
    batch["pose"] = torch.tensor([[0.0, 0.0, 0.3, 0.0], [0.1, 0.0, 0.2, 1.0]])
    b = model.completion_logit(batch)
    assert a[1] == b[1] and a[0] != b[0]  # the pose reaches the policy through the geometry only
    with pytest.raises(HwmError, match="pose"):
        model.completion_logit({k: v for k, v in batch.items() if k != "pose"})
    with pytest.raises(HwmError, match="two cameras"):
        preset("micro", variant="logic", triangulate_target=True, cameras=["observation.images.agentview"])


def _batch(cfg, vocab) -> dict:
    from hwm.models.vla.text_vla import WordTokenizer

    ids, mask = WordTokenizer(vocab, cfg.max_text_tokens)(["(pick butter_1 table)"] * 2)
    return {"images": torch.rand(2, 2, 3, cfg.image_size, cfg.image_size), "state": torch.randn(2, 5),
            "text_ids": ids, "text_mask": mask, "pose": torch.tensor([[0.0, 0.0, 0.2, 0.0], [0.1, 0.0, 0.2, 1.0]])}
