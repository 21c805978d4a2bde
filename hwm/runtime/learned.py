"""Adapters from the trained components to the runtime's protocols (:mod:`hwm.runtime.components`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hwm.logic.codec import format_atom, parse_atom
from hwm.logic.core import Atom, Problem


class LearnedStateEstimator:
    """The tiny state classifier on φ features (or the VLM adapter): the image gives the initial state."""

    def __init__(self, folder: str | Path, encoder: str | Path | None = None):
        from hwm.models.state.modeling_state import StateEstimator

        self.model = StateEstimator.load(folder, encoder)

    def estimate(self, obs: dict[str, np.ndarray], problem: Problem, env: Any) -> frozenset[Atom]:
        candidates = sorted(format_atom(a) for a in problem.candidate_atoms())
        images = {cam: obs[f"observation.images.{cam}"] for cam in self.model.classifier.cfg.cameras}
        est = self.model.estimate(images, obs["observation.state"], candidates)
        return frozenset(parse_atom(a, problem) for a in est.atoms)


class TrueSubgoal:
    """Oracle subgoal features: f_goal^{m+1} = φ(the image after the expert performs a_{m+1}).

    The expert runs in a twin simulator copied from the current physics state, so the real episode is
    untouched; this separates the visual world model's errors from the policy's (the oracle rows).
    """

    def __init__(self, encoder: str | Path, camera: str = "agentview", max_steps: int = 600):
        from hwm.models.encoder import load_frozen_encoder

        self.encoder = load_frozen_encoder(encoder)
        self.camera, self.max_steps = camera, max_steps
        self._twins: dict[str, Any] = {}

    def _twin(self, env: Any) -> Any:
        from hwm.sim.env import TabletopEnv

        u = env.unwrapped
        if u.task.name not in self._twins:
            self._twins[u.task.name] = TabletopEnv(u.task, image_size=u.image_size, cameras=(self.camera,),
                                                   max_steps=10**6, terminate_on_success=False)
        twin = self._twins[u.task.name]
        twin.reset(seed=0)
        for name in ("qpos", "qvel", "act", "ctrl"):
            getattr(twin.data, name)[:] = getattr(u.data, name)
        twin.data.time = u.data.time
        twin.target = u.target.copy()
        twin.refresh()
        return twin

    def image(self, env: Any, action: Any) -> np.ndarray:
        """The camera image once the expert has carried out ``action`` from the current state."""
        from hwm.runtime.components import ExpertPolicy

        twin = self._twin(env)
        if action is not None and action.applicable(twin.logical_state):
            expert = ExpertPolicy()
            expert.start(twin, "", action, None)
            for _ in range(self.max_steps):
                if expert.done_prob(None) > 0.5:
                    break
                twin.step(expert.act({}))
        return twin.render_camera(self.camera)

    def predict(self, obs: dict[str, np.ndarray], text: str, next_state: frozenset[Atom] | None,
                env: Any, action: Any) -> Any:
        import torch

        img = torch.from_numpy(self.image(env, action))[None]
        with torch.no_grad():
            return self.encoder.encode(img).tokens[0]
