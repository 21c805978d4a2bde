"""Dataset generation: expert episodes with two 128 px cameras, written as LeRobot v3 (2 workers)."""

from __future__ import annotations

import tempfile
import time

from hwm import seeds


def rows(quick: bool = False) -> list[dict]:
    from hwm.data.generate import GenerateJob, annotate, generate
    from hwm.tasks import list_tasks

    n = 6 if quick else 200
    with tempfile.TemporaryDirectory() as tmp:
        job = GenerateJob(out=f"{tmp}/ds", tasks=list_tasks("short"), episodes=n,
                          seed_start=seeds.EVAL.start, image_size=128)
        t0 = time.perf_counter()
        info = generate(job, workers=2)
        gen_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        report = annotate(f"{tmp}/ds")
        ann_s = time.perf_counter() - t0
    frames = info["total_frames"]
    return [
        {"name": f"generate {n} short-task episodes (2 cams, 128 px)", "value": gen_s / 60, "unit": "min",
         "note": f"{frames} frames, {frames / gen_s:.0f} frames/s, 2 workers; projected 200 episodes: "
         f"{gen_s / n * 200 / 60:.1f} min"},
        {"name": "replay annotation", "value": 100 * report["agreement"], "unit": "% frames agree",
         "note": f"{report['frames']} frames in {ann_s:.0f} s"},
    ]
