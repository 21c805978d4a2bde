"""Guided VLA: latency of one action chunk (k actions, 10 Euler steps), with and without the prefix
KV cache, and of one completion-head query; then the faster inference settings (5 Euler steps, the compiled
passes of ``--set compile=true``) and the policy's cost per control step with each (a chunk every
``n_action_steps`` steps, a completion-head query on the steps between). The compiled rows are left out of
the quick mode (compiling takes a minute on a cold cache). Uses a trained policy when one exists (HWM_VLA_MODEL, else
the shipped checkpoints/tiny/vla-hwm, else runs/vla/hwm/model), otherwise a random-init tiny H-WM
policy (same shapes)."""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

CANDIDATES = [os.environ.get("HWM_VLA_MODEL", ""), "checkpoints/tiny/vla-hwm", "runs/vla/hwm/model",
              "runs/vla/logic/model"]


def _policy():
    from hwm.models.vla.configuration_vla import VlaDerived, preset
    from hwm.models.vla.modeling_vla import GuidedVLA
    from hwm.models.vla.policy_vla import load_policy_parts
    from hwm.models.vla.text_vla import build_vocab, suite_texts

    for c in CANDIDATES:
        if c and (Path(c) / "config.json").is_file():
            return load_policy_parts(c)[0], c  # prepared for inference (fused weights), as the runtime loads it
    derived = VlaDerived(vocab=build_vocab(suite_texts()), goal_dim=128, goal_tokens=64)
    return GuidedVLA(preset("tiny", variant="hwm"), derived).prepare_inference(), "random-init tiny hwm"


def _median_ms(fn, reps: int) -> float:
    fn()
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1000 * statistics.median(times)


def rows(quick: bool = False) -> list[dict]:
    import torch

    from hwm.models.vla.text_vla import WordTokenizer

    torch.set_num_threads(1)  # batch-1 inference is dispatch-bound: one thread is fastest (and leaves a core)
    model, where = _policy()
    cfg, derived = model.cfg, model.derived
    ids, mask = WordTokenizer(derived.vocab, cfg.max_text_tokens)(["(put-in butter_1 drawer_1)"])
    state_dim = cfg.state_dim + (4 if cfg.command_input else 0)  # the triangulated target is computed inside
    batch = {"images": torch.rand(1, len(cfg.cameras), 3, cfg.image_size, cfg.image_size),
             "state": torch.randn(1, state_dim), "text_ids": ids, "text_mask": mask,
             "pose": torch.tensor([[0.0, 0.0, 0.2, 0.0]])}  # the raw TCP pose (triangulate_target reads it)
    if cfg.uses_goal:
        batch["goal_tokens"] = torch.randn(1, derived.goal_tokens, derived.goal_dim)
    noise = torch.randn(1, cfg.chunk_size, cfg.action_dim)
    reps = 10 if quick else 50
    with torch.no_grad():
        cached = _median_ms(lambda: model.sample_actions(batch, noise=noise, steps=10), reps)
        uncached = _median_ms(lambda: model.sample_actions(batch, noise=noise, steps=10, use_cache=False), reps)
        head = _median_ms(lambda: model.completion_logit(batch), reps)
        # The fused inference weights against the module-by-module path that training runs, interleaved call by
        # call so that a change in the machine's speed during the run hits both alike (a paired ratio).
        fused, pairs = model._fused, []
        for _ in range(reps):
            for weights in (fused, None):
                model._fused = weights
                t0 = time.perf_counter()
                model.sample_actions(batch, noise=noise, steps=10)
                pairs.append(time.perf_counter() - t0)
        model._fused = fused
        speedup = statistics.median(b / a for a, b in zip(pairs[::2], pairs[1::2], strict=True))
        five = _median_ms(lambda: model.sample_actions(batch, noise=noise, steps=5), reps)
        compiled = None if quick else _compiled_rows(model, batch, noise, reps)
    note = f"{where} ({cfg.variant}, {model.num_parameters / 1e6:.2f}M params), batch 1, 1 thread, median of {reps}"
    return [
        {"name": f"vla chunk of {cfg.chunk_size}, 10 Euler steps, cached prefix", "value": cached, "unit": "ms",
         "note": note},
        {"name": "vla chunk, no cache (prefix recomputed every step)", "value": uncached, "unit": "ms", "note": note},
        {"name": "vla cache speed-up", "value": uncached / cached, "unit": "x", "note": "no cache / cached"},
        {"name": "vla completion head query (understanding expert only)", "value": head, "unit": "ms", "note": note},
        {"name": "vla chunk: fused inference weights speed-up", "value": speedup, "unit": "x",
         "note": f"module-by-module / fused, median of {reps} interleaved pairs"},
        {"name": f"vla chunk of {cfg.chunk_size}, 5 Euler steps, cached prefix", "value": five, "unit": "ms",
         "note": note},
        *_per_step_rows("shipped settings (10 Euler steps)", cached, head),
        *_per_step_rows("5 Euler steps", five, head),
        *(compiled or []),
    ]


def _per_step_rows(label: str, chunk_ms: float, head_ms: float, n_action_steps: int = 2) -> list[dict]:
    """The policy's network time per control step: one chunk and n_action_steps - 1 head queries per chunk."""
    value = (chunk_ms + (n_action_steps - 1) * head_ms) / n_action_steps
    return [{"name": f"vla per control step, {label}", "value": value, "unit": "ms",
             "note": f"(chunk + {n_action_steps - 1} head query) / {n_action_steps}: n_action_steps={n_action_steps}"}]


def _compiled_rows(model, batch: dict, noise, reps: int) -> list[dict]:
    """compile=true against the eager passes, interleaved call by call (paired ratios), 10 and 5 Euler steps;
    no rows without a C++ compiler (compile_inference refuses)."""
    from hwm.errors import HwmError

    try:
        model.compile_inference()
    except HwmError:
        return []
    eager = {"chunk": lambda: model.sample_actions(batch, noise=noise, steps=10),
             "chunk5": lambda: model.sample_actions(batch, noise=noise, steps=5),
             "head": lambda: model.completion_logit(batch)}
    compiled = model._compiled
    for fn in eager.values():
        fn()  # compiles each pass once (the first call of a process)
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in eager}
    for _ in range(reps):
        for key, fn in eager.items():
            pair = []
            for use in (None, compiled):
                model._compiled = use
                t0 = time.perf_counter()
                fn()
                pair.append(time.perf_counter() - t0)
            times[key].append((pair[0], pair[1]))
    model._compiled = None
    ms = {k: 1000 * statistics.median(c for _, c in v) for k, v in times.items()}
    ratio = {k: statistics.median(e / c for e, c in v) for k, v in times.items()}
    note = f"compile=true (torch.compile, inductor), median of {reps} interleaved pairs with the eager pass"
    return [
        {"name": "vla chunk, 10 Euler steps, compiled", "value": ms["chunk"], "unit": "ms",
         "note": f"{ratio['chunk']:.2f}x faster than eager; {note}"},
        {"name": "vla chunk, 5 Euler steps, compiled", "value": ms["chunk5"], "unit": "ms",
         "note": f"{ratio['chunk5']:.2f}x faster than eager"},
        {"name": "vla completion head query, compiled", "value": ms["head"], "unit": "ms",
         "note": f"{ratio['head']:.2f}x faster than eager"},
        *_per_step_rows("5 Euler steps, compiled (the fast settings)", ms["chunk5"], ms["head"]),
    ]
