"""Visual world model, encoder φ and state estimator: per-query latency on this machine.

Uses the trained tiny models when present (HWM_VWM_MODEL, HWM_ENCODER_MODEL, HWM_STATE_MODEL), else
random-init tiny models of the same size (latency does not depend on the weights).
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path


def _first(*paths: str) -> Path:
    """The first of ``paths`` that holds a saved model (a local run, then the shipped checkpoint)."""
    for p in paths:
        if p and (Path(p) / "config.json").is_file():
            return Path(p)
    return Path(paths[-1])


VWM = _first(os.environ.get("HWM_VWM_MODEL", ""), "runs/vwm/tiny/model", "checkpoints/tiny/vwm")
ENCODER = _first(os.environ.get("HWM_ENCODER_MODEL", ""), "runs/encoder/tiny/model", "checkpoints/tiny/encoder")
STATE = _first(os.environ.get("HWM_STATE_MODEL", ""), "runs/state/tiny/model", "checkpoints/tiny/state-estimator")


def _median_ms(fn, n: int) -> float:
    fn()
    fn()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000 * statistics.median(times)


def rows(quick: bool = False) -> list[dict]:
    import numpy as np
    import torch

    from hwm.models.encoder import VisionEncoder, load_frozen_encoder
    from hwm.models.encoder import preset as enc_preset
    from hwm.models.state.atoms import candidate_atoms
    from hwm.models.state.configuration_state import preset as state_preset
    from hwm.models.state.modeling_state import StateClassifier, StateEstimator
    from hwm.models.vwm.configuration_vwm import preset
    from hwm.models.vwm.modeling_vwm import VisualWorldModel

    n = 5 if quick else 30
    threads = torch.get_num_threads()
    trained = (VWM / "config.json").is_file()
    enc = load_frozen_encoder(ENCODER) if (ENCODER / "config.json").is_file() else \
        VisionEncoder(enc_preset("tiny")).eval().requires_grad_(False)
    shape = {"feature_dim": enc.dim, "feature_tokens": enc.num_tokens}  # phi's token size
    vwm = VisualWorldModel.load(VWM) if trained else VisualWorldModel(preset("tiny"), **shape).eval()
    clf = (StateClassifier.load(STATE) if (STATE / "config.json").is_file()
           else StateClassifier(state_preset("tiny"), **shape))
    est = StateEstimator(clf.eval(), enc)
    rng = np.random.default_rng(0)
    images = {c: rng.integers(0, 255, (128, 128, 3), dtype=np.uint8) for c in vwm.cfg.obs_cameras}
    q = np.zeros(5, np.float32)
    action = "(put-in butter_1 drawer_1)"
    state = "(handempty) (in butter_1 drawer_1) (on butter_2 table) (open drawer_1)"

    def query_from_images():
        with torch.no_grad():
            toks = {c: enc.encode(torch.as_tensor(images[c])[None]).tokens[0] for c in vwm.cfg.obs_cameras}
            vwm.query(toks, q, action, state)

    toks = {c: enc.encode(torch.as_tensor(images[c])[None]).tokens[0] for c in vwm.cfg.obs_cameras}
    cands = candidate_atoms("loho/t1")
    note = f"{'trained' if trained else 'random-init'} tiny, {vwm.num_parameters / 1e6:.2f}M params, " \
           f"{vwm.inference.flow_steps} Euler steps, {threads} threads"
    return [
        {"name": "one VWM query (cached φ tokens -> f_pred)", "unit": "ms", "note": note,
         "value": _median_ms(lambda: vwm.query(toks, q, action, state), n)},
        {"name": "one VWM query from two 128 px images (φ + VWM)", "unit": "ms", "note": note,
         "value": _median_ms(query_from_images, n)},
        {"name": "encoder φ, one 128 px image", "unit": "ms", "note": f"{enc.num_tokens} tokens x {enc.dim}",
         "value": _median_ms(lambda: enc.encode(torch.as_tensor(images[vwm.cfg.obs_cameras[0]])[None]), n)},
        {"name": "state estimate from two images (loho/t1 candidates)", "unit": "ms",
         "note": f"{len(cands)} candidate atoms", "value": _median_ms(lambda: est.estimate(images, q, cands), n)},
    ]
