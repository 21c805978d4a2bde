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
        images = {cam: obs[cam] for cam in self.model.classifier.cfg.cameras}  # full keys, as in the dataset
        est = self.model.estimate(images, obs["observation.state"], candidates)
        return frozenset(parse_atom(a, problem) for a in est.atoms)


class TrueSubgoal:
    """Oracle subgoal features: f_goal^{m+1} = φ(the image after the expert performs a_{m+1}).

    The expert runs in a twin simulator copied from the current physics state, so the real episode is
    untouched; this separates the visual world model's errors from the policy's (the oracle rows).
    """

    # hwm.runtime.controller.builtin_only: why the part cannot run in another simulator
    builtin_only = "its true subgoal is rendered by the expert in a twin of the built-in scene"

    def __init__(self, encoder: str | Path, camera: str = "agentview", max_steps: int = 600):
        from hwm.models.encoder import load_frozen_encoder

        self.encoder = load_frozen_encoder(encoder)
        self.camera, self.max_steps = camera, max_steps
        self._twins: dict[str, Any] = {}

    def _twin(self, env: Any) -> Any:
        from hwm.errors import HwmError
        from hwm.sim.env import TabletopEnv

        u = env.unwrapped
        if not isinstance(u, TabletopEnv):
            raise HwmError(f"the true subgoal (oracle-plan-goal) runs the expert in a twin of the built-in simulator; "
                           f"{type(u).__name__} has none")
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
                a, done = expert.step({})
                if done > 0.5:
                    break
                twin.step(a)
        return twin.render_camera(self.camera)

    def predict(self, obs: dict[str, np.ndarray], text: str, next_state: frozenset[Atom] | None,
                env: Any, action: Any) -> Any:
        import torch

        img = torch.from_numpy(self.image(env, action))[None]
        with torch.no_grad():
            return self.encoder.encode(img).tokens[0]


def _obs_tokens(encoder: Any, obs: dict[str, np.ndarray], cameras: Any) -> dict[str, Any]:
    import torch

    imgs = torch.stack([torch.from_numpy(np.ascontiguousarray(obs[c])).permute(2, 0, 1) for c in cameras])
    with torch.no_grad():
        toks = encoder.encode(imgs).tokens.float()
    return {c: toks[i] for i, c in enumerate(cameras)}


class VwmSubgoal:
    """The visual world model: one query per subtask gives f_pred^{m+1} (φ tokens)."""

    def __init__(self, folder: str | Path, encoder: str | Path, seed: int = 0):
        from hwm.models.encoder import load_frozen_encoder
        from hwm.models.vwm.modeling_vwm import VisualWorldModel

        self.model = VisualWorldModel.load(folder)
        self.encoder = load_frozen_encoder(encoder)
        self.seed = seed

    def predict(self, obs: dict[str, np.ndarray], text: str, next_state: frozenset[Atom] | None,
                env: Any, action: Any) -> Any:
        from hwm.logic.codec import format_state

        toks = _obs_tokens(self.encoder, obs, self.model.cfg.obs_cameras)
        state = format_state(next_state) if next_state is not None else "(none)"
        return self.model.query(toks, obs["observation.state"], text, state, seed=self.seed)


class PixelSubgoal:
    """The pixel-level ablation: generate the subgoal image, then f_pred = φ(that image)."""

    def __init__(self, folder: str | Path, encoder: str | Path):
        from hwm.models.encoder import load_frozen_encoder
        from hwm.models.vwm.pixel_vwm import PixelSubgoalGenerator

        self.model = PixelSubgoalGenerator.load(folder)
        self.encoder = load_frozen_encoder(encoder)

    def predict(self, obs: dict[str, np.ndarray], text: str, next_state: frozenset[Atom] | None,
                env: Any, action: Any) -> Any:
        import torch
        import torch.nn.functional as F

        from hwm.logic.codec import format_state

        cam = self.model.cfg.goal_camera
        x = torch.from_numpy(np.ascontiguousarray(obs[cam])).permute(2, 0, 1)[None].float() / 255.0
        size = self.model.cfg.image_size
        if x.shape[-1] != size:
            x = F.interpolate(x, size=(size, size), mode="bilinear", antialias=True, align_corners=False)
        q = torch.as_tensor(obs["observation.state"], dtype=torch.float32)[None]
        state = format_state(next_state) if next_state is not None else "(none)"
        with torch.no_grad():
            img = self.model(x, q, self.model.encode_text([text], [state]))
            return self.encoder.encode(img).tokens[0].float()


class VlaSubtaskPolicy:
    """The guided VLA (any variant) behind the runtime's policy protocol."""

    def __init__(self, folder: str | Path, encoder: str | Path | None = None, seed: int = 0,
                 inference: dict[str, Any] | None = None):
        """``inference``: settings of how the trained policy acts (``VlaInferenceConfig`` fields), e.g.
        {"n_action_steps": 2}; the checkpoint's own settings otherwise."""
        from hwm.models.vla.policy_vla import VlaPolicy

        self.policy = VlaPolicy.load(folder, seed=seed, overrides=inference)
        if encoder is not None:
            from hwm.models.encoder import load_frozen_encoder

            self.policy.attach_encoder(load_frozen_encoder(encoder))
        self.variant = self.policy.cfg.variant
        self._text, self._goal, self._instruction = "", None, ""

    def begin_episode(self, seed: int) -> None:
        # The flow-matching noise is one stream per policy object; a worker reuses the object across
        # episodes, so without this an episode's noise (and result) depended on the worker's history.
        self.policy.reset(seed=seed)

    def start(self, env: Any, text: str, action: Any, goal: Any) -> None:
        from hwm.logic.codec import format_action

        self.policy.reset()
        self.policy.set_command(getattr(env.unwrapped, "target", None))  # the controller's own command
        self._goal = goal
        self._instruction = env.unwrapped.task.instruction
        # The language variant reads a sentence: keep the planner's own words when they map to no action.
        self._text = format_action(action) if action is not None else text

    def step(self, obs: dict[str, np.ndarray]) -> tuple[np.ndarray, float]:
        raw = self._text if self.variant == "language" and not self._text.startswith("(") else None
        out = self.policy.step(obs, self._text, self._goal, self._instruction, text=raw)
        return out.action, out.done_prob
