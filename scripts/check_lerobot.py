"""Read an hwm dataset with LeRobot's own loader (``lerobot-dataset``), in LeRobot's environment.

Two steps, two environments (LeRobot is never a dependency of hwm):

    .venv/bin/python scripts/check_lerobot.py reference DATASET     # hwm's reader: frames, tasks, actions
    LEROBOT_PY scripts/check_lerobot.py check DATASET               # LeRobot: the same, compared

``make check-lerobot`` runs both on a fresh 3-episode dataset. ``reference`` writes
``DATASET/lerobot_check_reference.npz``; ``check`` prints one line per check and writes
``DATASET/lerobot_check.json``; exit status 1 if a check fails.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REFERENCE = "lerobot_check_reference.npz"
HORIZON = 10  # action chunk asked of LeRobot with delta_timestamps


def reference(root: Path) -> None:
    from hwm.data.lerobot_format import DatasetReader

    r = DatasetReader(root)
    out: dict[str, np.ndarray] = {}
    meta = {"cameras": r.cameras, "fps": r.fps, "episodes": []}
    for ep, e in enumerate(r.episodes):
        first, last = e["dataset_from_index"], e["dataset_to_index"] - 1
        meta["episodes"].append({"index": ep, "first": first, "last": last, "task": e["tasks"][0],
                                 "task_index": int(r.column(ep, "task_index")[0])})
        out[f"action_{ep}"] = r.column(ep, "action")
        out[f"state_{ep}"] = r.column(ep, "observation.state")
        for cam in r.cameras:
            video = r.video(ep, cam)  # PyAV, rgb24
            out[f"{cam}_{ep}_first"], out[f"{cam}_{ep}_last"] = video[0], video[-1]
    out["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    np.savez_compressed(root / REFERENCE, **out)
    print(f"reference of {len(r.episodes)} episodes written to {root / REFERENCE}")


def _load_torchvision() -> None:
    """The torchvision wheels on the Python registry are built against CUDA torch; with the CPU torch
    their compiled operators (nms, roi_align, ...) do not load and ``import torchvision`` fails while
    registering them. LeRobot's dataset code uses none of them (only transforms), so here a missing
    torchvision operator is skipped instead of failing the import. Nothing of LeRobot is changed."""
    import torch
    import torch.library as tl

    original = tl.register_fake

    def register_fake(op, func=None, /, *args, **kwargs):
        if isinstance(op, str) and op.startswith("torchvision::"):
            try:
                torch._C._dispatch_find_schema_or_throw(op, "")
            except RuntimeError:
                return (lambda f: f) if func is None else func
        return original(op, func, *args, **kwargs)

    tl.register_fake = register_fake
    try:
        import torchvision  # noqa: F401
    finally:
        tl.register_fake = original


def check(root: Path) -> int:
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("HF_DATASETS_OFFLINE", "1")
    os.environ.setdefault("HF_HOME", tempfile.mkdtemp(prefix="hf-lerobot-check-"))  # caches outside the dataset
    _load_torchvision()
    import importlib.metadata

    import torch
    from ledataset.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
    from ledataset.datasets.video_utils import get_safe_default_codec

    ref = np.load(root / REFERENCE)
    meta_ref = json.loads(ref["meta"].tobytes())
    cams, fps, episodes = meta_ref["cameras"], meta_ref["fps"], meta_ref["episodes"]
    results: list[dict] = []

    def ok(name: str, passed: bool, detail: str = "") -> None:
        results.append({"check": name, "passed": bool(passed), "detail": detail})
        print(f"{'ok  ' if passed else 'FAIL'} {name}" + (f": {detail}" if detail else ""), flush=True)

    versions = {p: importlib.metadata.version(p) for p in ("lerobot-dataset", "torch", "datasets", "av")}
    backend = get_safe_default_codec()
    print(f"LeRobot loader: {versions}, video backend {backend}")
    repo_id = "hwm/check"
    t0 = time.time()
    meta = LeRobotDatasetMetadata(repo_id, root=root)
    ok("LeRobotDatasetMetadata loads", True, f"{meta.total_episodes} episodes, {meta.total_frames} frames, "
       f"fps {meta.fps}, video keys {meta.video_keys}, {time.time() - t0:.2f} s")
    ok("video keys are the cameras", list(meta.video_keys) == cams, str(meta.video_keys))
    for e in episodes:
        got = meta.get_task_index(e["task"])
        ok(f"get_task_index(episode {e['index']}'s instruction)", got == e["task_index"], f"{got}")
    shapes = {k: tuple(np.asarray(v).shape) for k, v in meta.stats[cams[0]].items()}
    ok("image stats shapes", all(s == ((1,) if k == "count" else (3, 1, 1)) for k, s in shapes.items()), str(shapes))

    t0 = time.time()
    ds = LeRobotDataset(repo_id, root=root)
    ok("LeRobotDataset loads", True, f"{time.time() - t0:.2f} s")
    total = episodes[-1]["last"] + 1
    ok("len(ds)", len(ds) == total, f"{len(ds)} (expected {total})")
    worst = 0
    for e in episodes:
        ep = e["index"]
        for where in ("first", "last"):
            i = e[where]
            item = ds[i]
            t = int(item["frame_index"])
            ok(f"ds[{i}] is episode {ep}'s {where} frame", int(item["episode_index"]) == ep and int(item["index"]) == i
               and t == (0 if where == "first" else i - e["first"]), f"episode {int(item['episode_index'])}, frame {t}")
            ok(f"ds[{i}]['task']", item["task"] == e["task"], repr(item["task"]))
            state = ref[f"state_{ep}"][t]
            ok(f"ds[{i}]['observation.state']", np.allclose(item["observation.state"].numpy(), state, atol=0),
               "")
            for cam in cams:
                img = item[cam]
                want = ref[f"{cam}_{ep}_{where}"]  # (H, W, 3) uint8 from PyAV
                got = (img.permute(1, 2, 0).numpy() * 255).round().astype(np.int16)
                diff = int(np.abs(got - want.astype(np.int16)).max()) if got.shape == want.shape else 999
                worst = max(worst, diff)
                ok(f"ds[{i}][{cam!r}] equals our decoded frame", img.dtype == torch.float32 and diff == 0,
                   f"shape {tuple(img.shape)}, max |difference| {diff}/255")

    loader = torch.utils.data.DataLoader(ds, batch_size=8, shuffle=True, num_workers=0,
                                         generator=torch.Generator().manual_seed(0))
    batch = next(iter(loader))
    h, w = ref[f"{cams[0]}_0_first"].shape[:2]
    ok("DataLoader batch", batch[cams[0]].shape == (8, 3, h, w) and batch["action"].shape[0] == 8
       and len(batch["task"]) == 8, f"{cams[0]} {tuple(batch[cams[0]].shape)}, action {tuple(batch['action'].shape)}, "
       f"{len(batch['task'])} tasks")

    delta = {"action": [k / fps for k in range(HORIZON)], cams[0]: [-1 / fps, 0.0]}
    dsd = LeRobotDataset(repo_id, root=root, delta_timestamps=delta)
    for e in episodes:
        ep, n = e["index"], e["last"] - e["first"] + 1
        actions = ref[f"action_{ep}"]
        item = dsd[e["last"] - 2]  # 3 frames before the end: 7 of 10 actions are padding
        pad = item["action_is_pad"].tolist()
        want = actions[np.minimum(np.arange(n - 3, n - 3 + HORIZON), n - 1)]
        ok(f"delta_timestamps action chunk near episode {ep}'s end",
           pad == [False] * 3 + [True] * (HORIZON - 3) and np.allclose(item["action"].numpy(), want, atol=0),
           f"action {tuple(item['action'].shape)}, is_pad {sum(pad)}/{HORIZON}")
        item = dsd[e["first"]]
        ok(f"delta_timestamps previous frame at episode {ep}'s start",
           item[f"{cams[0]}_is_pad"].tolist() == [True, False] and tuple(item[cams[0]].shape) == (2, 3, h, w),
           f"{cams[0]} {tuple(item[cams[0]].shape)}, is_pad {item[f'{cams[0]}_is_pad'].tolist()}")
    failed = [r for r in results if not r["passed"]]
    summary = {"versions": versions, "video_backend": backend, "checks": len(results), "failed": len(failed),
               "max_pixel_difference": worst, "results": results}
    (root / "lerobot_check.json").write_text(json.dumps(summary, indent=1))
    print(f"{len(results) - len(failed)} passed, {len(failed)} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] not in ("reference", "check"):
        raise SystemExit(__doc__)
    path = Path(sys.argv[2])
    if sys.argv[1] == "reference":
        reference(path)
    else:
        raise SystemExit(check(path))
