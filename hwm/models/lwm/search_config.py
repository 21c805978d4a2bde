"""The settings of the logical world model's plan search (:func:`hwm.models.lwm.search_lwm.plan_with_lwm`).

Kept apart from the search itself so that reading or checking a setting (the command line's ``--search`` and
``--set``, a method's options) needs no torch. Every field is checked when a config is built (type, range).
"""

from __future__ import annotations

from dataclasses import dataclass

from hwm.configs import Checked, ranged
from hwm.errors import HwmError

STRATEGIES = ("beam", "best-first")


@dataclass
class SearchConfig(Checked):
    beam_width: int = ranged(2, lo=1)
    # Sampled proposals per beam and step. 8 rather than 4: LoHo plan success 95% against 88%, and
    # with each prompt read once for all its samples a LoHo plan takes 1.83 s (median), not 2.12 s.
    proposals: int = ranged(8, lo=1)
    temperature: float = ranged(0.7, lo=0)  # 0: greedy decoding
    max_steps: int = ranged(30, lo=0)  # 0: no search (later best_of searches may be cut to 0)
    use_judge: bool = True
    verifier: bool = False
    left_weight: float = ranged(0.5, lo=0)
    seed: int = ranged(0, lo=0)  # no upper bound: restarts and episodes add to it
    constrain_objects: bool = True  # never decode the name of an object the problem does not have
    # Drop a candidate whose predicted state was already reached in this search: a pick followed by
    # a place back where it was is a loop, and beams otherwise fill up with such loops.
    avoid_revisits: bool = True
    # When every proposal of a step is unusable, draw again (hotter) this many times before giving up.
    resample: int = ranged(2, lo=0)
    # Reject a proposal that contradicts the state it was proposed from: its stated reasons
    # ("because") must hold there and its "del" atoms must be there. This checks the model's output
    # against its own state only; it knows nothing of the action schemas (that is the verifier).
    self_consistent: bool = True
    # The start state may lack true atoms (a state estimator's miss, the robustness eval's dropout).
    # Then a stated reason or "del" atom absent from the state is not a contradiction but the
    # model's inference of a hidden fact: it is believed (added to the state) instead of rejected.
    # Only reasons that contradict the state ("(not p)" with p present) still reject, and claims about an object
    # the state already describes (believed_state).
    incomplete_state: bool = False
    # Decode each proposal's positive reasons from its state's atoms (hwm/models/lwm/constrain_lwm.py), so
    # that a sample which would copy a goal atom as a reason names a true fact instead. Only with
    # self_consistent (it enforces while decoding what that check would reject) and a complete state.
    ground_reasons: bool = True
    # With incomplete_state: every atom a proposal asks us to believe costs this much log-score along the
    # path, so that a proposal that needs no hidden fact wins over one that invents one (measured: a
    # model that samples more freely "put in" the object it does not hold, believing it grasped).
    believe_weight: float = ranged(1.0, lo=0)
    # When no beam has a usable child, continue from the best alternatives set aside at the latest
    # step that had some (depth-first backtracking), instead of giving up.
    backtrack: bool = True
    # Rank also by the goal atoms still missing from the *predicted* state (0 = judge only).
    goal_weight: float = ranged(1.0, lo=0)
    # When a search ends without reaching the goal (in its own predicted states), search again with
    # other sampling seeds, this many times: sampled search from one fixed seed fails the same way
    # on every episode that starts from the same state.
    restarts: int = ranged(2, lo=0)
    # Proposals per beam in those later searches (0 = ``proposals``): a search that failed with 8 samples
    # per state draws more, so that the easy problems keep the first search's speed (measured on 10 random
    # problems of 10-20 steps: 16 after a failure solves 6 against 4; 16 from the start cost LoHo 1%).
    restart_proposals: int = ranged(16, lo=0)
    # Keep searching with fresh seeds until this many searches have reached the goal (or restarts +
    # best_of searches are spent) and return the shortest plan. Judged in the model's own predicted
    # states: no symbolic check. After a plan of M steps, later searches stop at M - 1 steps.
    best_of: int = ranged(1, lo=1)
    # "beam": keep the beam_width best children of the current beams at every depth (backtracking only when
    # none is usable). "best-first": a tree search that keeps every unexpanded node in one frontier and
    # expands the beam_width best of them, at any depth, per iteration; it returns to an earlier, better node
    # as soon as a branch turns out worse, where beam search keeps going down the branch it holds.
    strategy: str = "beam"
    # best-first: iterations (each expands up to beam_width nodes) before the search gives up.
    expansions: int = ranged(60, lo=1)

    def __post_init__(self) -> None:
        super().__post_init__()  # types, finite numbers, the ranges declared above
        if self.strategy not in STRATEGIES:
            raise HwmError(f"SearchConfig.strategy must be 'beam' or 'best-first', got {self.strategy!r}")

    @classmethod
    def greedy(cls) -> SearchConfig:
        return cls(beam_width=1, proposals=1, temperature=0.0, use_judge=False, restarts=0)
