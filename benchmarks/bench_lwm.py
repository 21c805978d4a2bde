"""Logical world model: planning latency with the trained tiny model (skipped when none is trained)."""

from __future__ import annotations

import os
import statistics
import time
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
    # One proposal step: greedy continuations of 8 different prompts (the same tokens on both paths), our
    # KV-cached decoder vs transformers' generate().
    from hwm.data.traces import search_prompt

    problems = [load_task(n).problem() for n in [*list_tasks("loho"), *list_tasks("short")][:8]]
    prompts = [search_prompt(p, p.init) for p in problems]
    step_ms = {}
    for fast in (True, False):
        model.inference.fast_decode = fast
        times = []
        for _ in range(2 if quick else 8):
            t0 = time.perf_counter()
            model.generate(prompts, max_new_tokens=80, stop_word="missing")
            times.append(time.perf_counter() - t0)
        step_ms[fast] = 1000 * statistics.median(times)
    out.append({"name": "lwm proposal step, KV-cached decoder (decode_lwm)", "value": step_ms[True], "unit": "ms",
                "note": f"8 prompts, greedy; {step_ms[False] / step_ms[True]:.1f}x faster than generate()"})
    out.append({"name": "lwm proposal step, transformers generate()", "value": step_ms[False], "unit": "ms",
                "note": "same prompts, same tokens"})
    # One sampled search step as the runtime draws it: 2 beams x 8 proposals, each prompt read once and its
    # samples sharing one cache slot while their tokens agree, against decoding every row on its own.
    model.inference.fast_decode = True
    dec, stop, pad = model._fast_decoder(), model._stop_ids("missing"), model.tokenizer.pad_token_id
    ids = [model.prompt_ids(p) for p in prompts[:2]]
    shared_ms = {}
    for shared in (True, False):
        times = []
        for _ in range(2 if quick else 8):
            gen = torch.Generator().manual_seed(0)
            t0 = time.perf_counter()
            if shared:
                dec.decode(ids, 80, stop, pad, 0.7, generator=gen, repeats=8)
            else:
                dec.decode([i for i in ids for _ in range(8)], 80, stop, pad, 0.7, generator=gen)
            times.append(time.perf_counter() - t0)
        shared_ms[shared] = 1000 * statistics.median(times)
    out.append({"name": "lwm sampled step, 2 prompts x 8 proposals, shared prompt and history",
                "value": shared_ms[True], "unit": "ms", "note": f"{shared_ms[False] / shared_ms[True]:.2f}x faster "
                f"than every row on its own ({shared_ms[False]:.1f} ms); the same tokens"})
    from hwm import seeds as seed_ranges
    from hwm.runtime.methods import RUNTIME_BEST_OF
    from hwm.tasks import random_problem

    loho = [load_task(name).problem() for name in list_tasks("loho")]
    # 10-step goals of the random generator on EVAL seeds (the length the budget names)
    ten = [random_problem(seed_ranges.EVAL.start + 500 + i, 10, 10).spec.problem() for i in range(1 if quick else 5)]
    some = loho[:2] if quick else loho  # the quick mode is a smoke run
    runs = (("LoHo task", "beam search + judge, 8 proposals", SearchConfig(), True, some),
            ("LoHo task", "beam search + judge, generate()", SearchConfig(), False, some[:1] if quick else loho),
            ("LoHo task", "greedy", SearchConfig.greedy(), True, some),
            ("LoHo task", f"the runtime's search: best of {RUNTIME_BEST_OF}", SearchConfig(best_of=RUNTIME_BEST_OF),
             True, some[:1] if quick else loho),
            ("10-step random goal", "beam search + judge, 8 proposals", SearchConfig(), True, ten))
    for what, label, cfg, fast, problems in runs:
        model.inference.fast_decode = fast
        times, ok = [], 0
        for problem in problems:
            for s in range(1 if quick else 3):
                cfg.seed = s
                r = plan_with_lwm(model, problem, cfg=cfg)
                times.append(r.seconds)
                ok += check_plan(problem, r.actions).ok
        out.append({"name": f"lwm plan a {what} ({label})", "value": statistics.median(times), "unit": "s",
                    "note": f"median of {len(times)}, {ok}/{len(times)} valid; {model.num_parameters / 1e6:.2f}M "
                    "params, 1 thread"})
    model.inference.fast_decode = True
    return out
