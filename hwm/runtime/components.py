"""What the hierarchical runtime needs from each part, as small protocols, plus the parts that need no
training: the classical planner, the ground-truth state reader and the scripted expert.

Learned parts (logical world model, visual world model, state estimator, guided VLA) are adapted to
these protocols in :mod:`hwm.runtime.learned`; the controller only ever sees the protocols, so an
oracle can stand in for any learned part (the paper's error analysis rows).
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from hwm.logic.core import Atom, GroundAction, Problem


@dataclass
class PlanOutput:
    """A plan as the runtime uses it: one subtask per entry.

    ``actions`` are ground actions (``None`` where a language planner's sentence maps to no action);
    ``texts`` the conditioning text the policy gets per subtask (canonical action text, or a sentence);
    ``states`` the predicted logical states X_0..X_M (empty when the planner does not predict states).
    """

    actions: list[GroundAction | None]
    texts: list[str]
    states: list[frozenset[Atom]] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)
    ok: bool = True
    reason: str = ""


class StateEstimator(Protocol):
    def estimate(self, obs: dict[str, np.ndarray], problem: Problem, env: Any) -> frozenset[Atom]: ...


class Planner(Protocol):
    """``begin_episode(seed)`` sets any sampling seed from the episode's: a sampled search drawn with one
    fixed seed gives every episode that starts from the same state the same plan, so a task's N
    episodes would measure one plan draw, not the planner."""

    def begin_episode(self, seed: int) -> None: ...

    def plan(self, problem: Problem, init: frozenset[Atom]) -> PlanOutput: ...


class SubgoalModel(Protocol):
    """The visual world model: f_pred^{m+1} from obs_m, a_{m+1}, X_{m+1} (once per subtask)."""

    def predict(self, obs: dict[str, np.ndarray], text: str, next_state: frozenset[Atom] | None,
                env: Any, action: GroundAction | None) -> Any: ...


class SubtaskPolicy(Protocol):
    """The low-level policy: conditioned once per subtask, then queried every control step.

    ``step(obs)`` returns the next action and the completion head's P(the subtask is done) for
    ``obs``, from one pass over the shared prefix; the runtime advances instead of acting when the
    probability passes its threshold. ``begin_episode(seed)`` restarts any sampling noise, so that an
    episode's result depends on its seed only, not on which episodes the same worker ran before.
    """

    def begin_episode(self, seed: int) -> None: ...

    def start(self, env: Any, text: str, action: GroundAction | None, goal: Any) -> None: ...

    def step(self, obs: dict[str, np.ndarray]) -> tuple[np.ndarray, float]: ...


# ----------------------------------------------------------------------------- untrained parts
class GroundTruthState:
    """Reads the simulator's predicate classifiers (the 'ground-truth state' row)."""

    reads_images = False  # hwm.runtime.controller.reads_images

    def estimate(self, obs: dict[str, np.ndarray], problem: Problem, env: Any) -> frozenset[Atom]:
        return env.unwrapped.logical_state


class ClassicalPlanner:
    """A* with LM-cut on the symbolic layer (the oracle plan when the state is true)."""

    def begin_episode(self, seed: int) -> None:
        """Deterministic: nothing to reseed."""

    def plan(self, problem: Problem, init: frozenset[Atom]) -> PlanOutput:
        from hwm.errors import PlanningFailed
        from hwm.logic.codec import format_action
        from hwm.logic.planner import plan

        try:
            result = plan(problem, init=init, timeout_s=30)
        except PlanningFailed as e:
            return PlanOutput([], [], ok=False, reason=f"classical planner: {e}")
        return PlanOutput(list(result.actions), [format_action(a) for a in result.actions],
                          list(result.states), {"seconds": result.seconds})


class ExpertPolicy:
    """The scripted expert behind the policy protocol: the upper bound of a low-level policy.

    It reads the true simulator state (it is an oracle), so its completion signal is the action's
    effect holding in the true state.
    """

    reads_images = False

    def __init__(self, max_attempts: int = 3) -> None:
        self.max_attempts = max_attempts
        self._gen: Generator[np.ndarray, None, Any] | None = None
        self._expert: Any = None
        self._action: GroundAction | None = None
        self._env: Any = None
        self._attempt = 0

    def begin_episode(self, seed: int) -> None:
        """Deterministic: nothing to reseed."""

    def start(self, env: Any, text: str, action: GroundAction | None, goal: Any) -> None:
        from hwm.sim.backends import backend_of

        if self._expert is None or self._env is not env:  # the built-in expert or LIBERO's, as the env is
            self._env, self._expert = env, backend_of(env).expert(env)
        self._action, self._attempt = action, 0
        self._gen = self._expert.execute(action) if action is not None else None

    def step(self, obs: dict[str, np.ndarray]) -> tuple[np.ndarray, float]:
        while self._gen is not None:
            try:
                return np.asarray(next(self._gen), dtype=np.float32), 0.0
            except StopIteration:
                self._gen = None
                # A primitive that ended without its effect (a slipped grasp) is retried, as in the
                # expert's own rollouts.
                if (self._action is not None and not self._done() and self._attempt + 1 < self.max_attempts
                        and self._action.applicable(self._env.unwrapped.logical_state)):
                    self._attempt += 1
                    self._gen = self._expert.execute(self._action, self._attempt)
        hold = self._expert._hold() if self._expert is not None else np.zeros(5, dtype=np.float32)
        # Done once the primitive (which retreats after the effect holds) has finished with the effect.
        return hold, 1.0 if self._done() else 0.0

    def _done(self) -> bool:
        return self._action is not None and self._action.effect_holds(self._env.unwrapped.logical_state)
