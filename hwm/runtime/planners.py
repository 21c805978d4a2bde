"""The learned planners behind the runtime's :class:`~hwm.runtime.components.Planner` protocol."""

from __future__ import annotations

import re
from pathlib import Path

from hwm.logic.codec import format_action
from hwm.logic.core import Atom, Problem
from hwm.runtime.components import PlanOutput


class LwmPlanner:
    """The logical world model's search (M_L^search proposals ranked by M_L^eval)."""

    def __init__(self, folder: str | Path, **search: object):
        from hwm.models.lwm.modeling_lwm import LogicalWorldModel
        from hwm.models.lwm.search_lwm import SearchConfig

        self.model = LogicalWorldModel.load(folder)
        self.model.eval()
        self.base = SearchConfig(**search)  # type: ignore[arg-type]
        self.cfg = self.base

    def begin_episode(self, seed: int) -> None:
        import dataclasses

        self.cfg = dataclasses.replace(self.base, seed=self.base.seed + seed)

    def plan(self, problem: Problem, init: frozenset[Atom]) -> PlanOutput:
        from hwm.models.lwm.search_lwm import plan_with_lwm

        out = plan_with_lwm(self.model, problem, init, self.cfg)
        return PlanOutput(list(out.actions), [format_action(a) for a in out.actions], list(out.states),
                          {"seconds": round(out.seconds, 3), "judgements": out.judgements,
                           "proposals": out.proposals, "rejected": out.rejected, "restarts": out.restarts},
                          ok=out.reached_goal and bool(out.actions), reason=out.reason)


_NUMBERED = re.compile(r"(?:^|\.)\s*\d+\.\s")  # "1. " at the start or after a sentence


def split_subtasks(text: str) -> list[str]:
    """``"1. pick up the butter 1 from the table. 2. ..."`` → the sentences, without numbers."""
    parts = [p.strip().rstrip(".").strip() for p in _NUMBERED.split(text)]
    return [p for p in parts if p]


class LanguagePlanner:
    """The paper's 'LLM-guided' baseline: the same model size trained to write the plan as numbered
    natural-language subtasks, with no states. Sentences that map to no action stay in the plan (the
    language-guided policy is conditioned on the sentence); they count against Q-Score only through
    what the policy then does."""

    def __init__(self, folder: str | Path, max_new_tokens: int = 256):
        from hwm.models.lwm.modeling_lwm import LogicalWorldModel

        self.model = LogicalWorldModel.load(folder)
        self.model.eval()
        self.max_new_tokens = max_new_tokens

    def begin_episode(self, seed: int) -> None:
        """Greedy decoding: nothing to reseed."""

    def plan(self, problem: Problem, init: frozenset[Atom]) -> PlanOutput:
        from hwm.data.traces import header, sentence_to_action

        # The same constraint as the logical world model's decoding: no object of another scene.
        text = self.model.generate([header(problem, init) + "<subtasks>"], temperature=0.0,
                                   max_new_tokens=self.max_new_tokens,
                                   bad_words_ids=self.model.absent_object_tokens(sorted(problem.objects)))[0][0]
        sentences = split_subtasks(text)
        actions = [sentence_to_action(s, problem) for s in sentences]
        unmapped = sum(a is None for a in actions)
        return PlanOutput(actions, sentences, [], {"raw": text.strip(), "unmapped": unmapped},
                          ok=bool(sentences), reason="" if sentences else "the planner wrote no subtask")
