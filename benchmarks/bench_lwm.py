"""Logical world model: planning latency with the trained tiny model (skipped when none is trained)."""

from __future__ import annotations

import os
import statistics
from pathlib import Path

MODEL = Path(os.environ.get("HWM_LWM_MODEL", "checkpoints/tiny/lwm"))


def rows(quick: bool = False) -> list[dict]:
    if not (MODEL / "config.json").is_file():
        return [{"name": "lwm planning latency", "value": "n/a", "unit": "",
                 "note": f"no trained model at {MODEL} (hwm train lwm; or set HWM_LWM_MODEL)"}]
    import torch

    from hwm.logic.validate import check_plan
    from hwm.models.lwm.modeling_lwm import LogicalWorldModel
    from hwm.models.lwm.search_lwm import SearchConfig, plan_with_lwm
    from hwm.tasks import list_tasks, load_task

    torch.set_num_threads(1)
    model = LogicalWorldModel.load(MODEL)
    out = []
    for label, cfg in (("beam search + judge", SearchConfig()), ("greedy", SearchConfig.greedy())):
        times, ok = [], 0
        seeds = 1 if quick else 3
        for name in list_tasks("loho"):
            problem = load_task(name).problem()
            for s in range(seeds):
                cfg.seed = s
                r = plan_with_lwm(model, problem, cfg=cfg)
                times.append(r.seconds)
                ok += check_plan(problem, r.actions).ok
        out.append({"name": f"lwm plan a LoHo task ({label})", "value": statistics.median(times), "unit": "s",
                    "note": f"median of {len(times)}, {ok}/{len(times)} valid; {model.num_parameters / 1e6:.2f}M "
                    "params, 1 thread"})
    return out
