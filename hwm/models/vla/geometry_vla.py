"""Where is the target, in metres, from where two cameras see it? (``VlaConfig.triangulate_target``)

Measured on the tiny policy: its image tokenizer locates the named object to under a pixel near the
grasp (keypoint 0 of each camera, trained towards the object's image position), while its grounding head,
reading [CLS], sees offsets of 0-3 cm there with gain 0.1-0.4: turning an image position into a metric
offset needs the camera's perspective and the gripper's yaw, a product the small transformer does not
learn from demonstrations that come down centred. The same keypoint through the exact camera model gives
the offset to 0.25 cm. So the policy gets that geometry as an input: the ray of keypoint 0 in each camera
(pinhole models from ``hwm.sim.env.camera_geometry``, stored in the checkpoint's derived values), their
closest point, and how far apart the rays pass (large when a keypoint is not on the object). In training,
the random-shift augmentation moves a camera's keypoint with its image, so the point is off by up to that
shift: a small, deliberate calibration noise.
"""

from __future__ import annotations

import math

import torch

FEATURES = 4  # offset of the triangulated point from the TCP (x, y, z) / grounding_scale, and the ray gap


def camera_rays(geometry: dict, cameras: list[str], uv: torch.Tensor, pose: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
    """Image positions ``uv`` [B, C, 2] ([-1, 1], x right, y down) and TCP poses ``pose`` [B, 4] (x, y, z,
    yaw) -> ray origins and unit directions in the world, each [B, C, 3]."""
    b = uv.shape[0]
    cos, sin = torch.cos(pose[:, 3]), torch.sin(pose[:, 3])
    zero, one = torch.zeros_like(cos), torch.ones_like(cos)
    yaw = torch.stack([cos, -sin, zero, sin, cos, zero, zero, zero, one], -1).view(b, 3, 3)
    origins, dirs = [], []
    for c, name in enumerate(cameras):
        g = geometry[name]
        t = math.tan(math.radians(g["fovy"]) / 2)
        rot = uv.new_tensor(g["rot"]).view(3, 3)
        local = torch.stack([uv[:, c, 0] * t, -uv[:, c, 1] * t, -torch.ones_like(uv[:, c, 0])], -1)  # looks along -z
        d = local @ rot.T  # [B, 3] in the world at yaw 0 / for a static camera
        o = uv.new_tensor(g["pos"]).expand(b, 3)
        if g["gripper"]:
            d = (yaw @ d[..., None])[..., 0]
            o = pose[:, :3] + (yaw @ o[..., None])[..., 0]
        origins.append(o)
        dirs.append(d / d.norm(dim=-1, keepdim=True))
    return torch.stack(origins, 1), torch.stack(dirs, 1)


def triangulate(origins: torch.Tensor, dirs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Two rays per row ([B, 2, 3] each) -> the midpoint of their closest points [B, 3] and the distance
    between those points [B] (parallel rays: the first ray's point nearest the second's origin)."""
    o1, o2 = origins[:, 0], origins[:, 1]
    d1, d2 = dirs[:, 0], dirs[:, 1]
    w = o1 - o2
    b = (d1 * d2).sum(-1)
    d, e = (d1 * w).sum(-1), (d2 * w).sum(-1)
    denom = (1 - b * b).clamp(min=1e-6)  # unit directions: a = c = 1
    s = (b * e - d) / denom
    t = (e - b * d) / denom
    p1, p2 = o1 + s[:, None] * d1, o2 + t[:, None] * d2
    return (p1 + p2) / 2, (p1 - p2).norm(dim=-1)


def target_features(geometry: dict, cameras: list[str], keypoints: torch.Tensor, pose: torch.Tensor,
                    scale: float) -> torch.Tensor:
    """Keypoint 0 of each camera [B, C, 2] and the TCP pose [B, 4] -> [B, FEATURES] policy inputs."""
    point, gap = triangulate(*camera_rays(geometry, cameras, keypoints, pose))
    return torch.cat([(point - pose[:, :3]) / scale, gap[:, None] / scale], -1).clamp(-10, 10)
