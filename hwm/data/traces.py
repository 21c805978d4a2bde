r"""Chain-of-thought traces for the logical world model (paper §Logical World Model).

Every record is a ``prompt`` and a ``completion`` (the model's part; the training loss covers only
it), plus ``meta``. Three kinds, all in the canonical codec of :mod:`hwm.logic.codec`:

``search``  M_L^search: propose the next action and predict the next state.
    prompt      <objects> movable: a b; surface: table; drawer: drawer_1
                <goal> (in a drawer_1) ...
                <state> (handempty) (on a table) ...
                <propose>
    completion  because: (handempty) (on a table) | action: (pick a table) |
                add: (grasped a) | del: (handempty) (on a table) | missing: (in a drawer_1)

``judge``   M_L^eval: score a proposed step.
    prompt      (the same header) <action> (pick a table) <add> (grasped a) <del> ... <judge>
    completion  verdict: ok | left: 3 | progress: 1/3
                verdict: detour | left: 5 | progress: 0/3      applicable, but not towards the goal
                verdict: inapplicable | failed: (handempty)    a precondition does not hold
                verdict: inconsistent | wrong: (on a table)     the predicted effects are wrong

``plan``    whole-plan generation (for greedy decoding, and the language-decomposition baseline
            when ``language=True``: numbered natural-language subtask instructions, no states).

``because`` lists the preconditions that hold, negative ones as ``(not (closed drawer_1))``.
The transition is written as its effects (``add``/``del``): the predicted next state is
X' = (X \ del) ∪ add, which keeps records short (a full 20-step state is ~100 tokens). ``missing``
lists goal atoms still false after the step (``(none)`` when the goal is reached); it comes last
so that a planner in a hurry may stop generating after ``del``. ``left`` (in judge records) is the
optimal number of steps from the next state. Deterministic from a seed.

Records keep the prompts above; a model trained with ``LwmConfig.prompt_missing`` reads every prompt
with one more line, ``<missing>`` (the goal atoms the state lacks), added by :func:`with_missing` on the
way in, in training and in search alike.
"""

from __future__ import annotations

import json
import random
import re
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

from hwm.errors import PlanningFailed
from hwm.logic.codec import EMPTY_STATE, format_action, format_atom, format_state
from hwm.logic.core import Atom, GroundAction, Problem
from hwm.logic.planner import plan

KINDS = ("search", "judge", "plan")
VERDICTS = ("ok", "detour", "inapplicable", "inconsistent")


@dataclass(frozen=True)
class TraceRecord:
    kind: str
    prompt: str
    completion: str
    meta: dict = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)


# ----------------------------------------------------------------------------- text pieces
def format_objects(problem: Problem) -> str:
    by_type: dict[str, list[str]] = {}
    for obj, typ in sorted(problem.objects.items()):
        by_type.setdefault(typ, []).append(obj)
    return "; ".join(f"{t}: {' '.join(names)}" for t, names in sorted(by_type.items()))


def header(problem: Problem, state: frozenset[Atom]) -> str:
    return (
        f"<objects> {format_objects(problem)}\n<goal> {format_state(problem.goal)}\n"
        f"<state> {format_state(state)}\n"
    )


_ATOM = re.compile(r"\([^()]*\)")


def with_missing(prompt: str) -> str:
    """The prompt with a ``<missing>`` line after its ``<state>`` line: the goal atoms that the state
    lacks (set difference of the two lines' texts; no knowledge of the actions). A model trained on
    such prompts (``LwmConfig.prompt_missing``) need not match the goal against the state itself to
    see which objects still have to move. Prompts without a goal and a state line are unchanged."""
    lines = prompt.split("\n")
    goal = next((ln for ln in lines if ln.startswith("<goal> ")), None)
    at = next((k for k, ln in enumerate(lines) if ln.startswith("<state> ")), None)
    if goal is None or at is None or (at + 1 < len(lines) and lines[at + 1].startswith("<missing> ")):
        return prompt
    have = set(_ATOM.findall(lines[at]))
    missing = [a for a in _ATOM.findall(goal) if a not in have]
    lines.insert(at + 1, "<missing> " + (" ".join(missing) if missing else EMPTY_STATE))
    return "\n".join(lines)


def search_prompt(problem: Problem, state: frozenset[Atom]) -> str:
    return header(problem, state) + "<propose>"


def judge_prompt(
    problem: Problem, state: frozenset[Atom], action: str, add: frozenset[Atom], delete: frozenset[Atom]
) -> str:
    return (header(problem, state) + f"<action> {action}\n<add> {format_state(add)}\n"
            f"<del> {format_state(delete)}\n<judge>")


def effects(state: frozenset[Atom], next_state: frozenset[Atom]) -> tuple[frozenset[Atom], frozenset[Atom]]:
    """The (add, del) that turn ``state`` into ``next_state``."""
    return next_state - state, state - next_state


def apply_effects(state: frozenset[Atom], add: frozenset[Atom], delete: frozenset[Atom]) -> frozenset[Atom]:
    return (state - delete) | add


def because(action: GroundAction) -> str:
    parts = [format_atom(a) for a in sorted(action.pre)]
    parts += [f"(not {format_atom(a)})" for a in sorted(action.pre_neg)]
    return " ".join(parts) if parts else EMPTY_STATE


def search_completion(problem: Problem, action: GroundAction, next_state: frozenset[Atom]) -> str:
    # The preconditions come first: a small model then copies them from the state before it names
    # the action, which keeps its proposals applicable (measured: docs/lwm.md).
    return (
        f" because: {because(action)} | action: {format_action(action)} | "
        f"add: {format_state(action.add)} | del: {format_state(action.delete)} | "
        f"missing: {format_state(problem.goal - next_state)}"
    )


def progress(problem: Problem, state: frozenset[Atom]) -> str:
    return f"{len(problem.goal & state)}/{len(problem.goal)}"


# ----------------------------------------------------------------------------- language baseline
# One sentence per action schema: the language-decomposition planner writes these, the language-guided
# policy reads them (hwm.models.vla.text_vla), so both sides share this table.
SENTENCE_TEMPLATES = {
    "pick": "pick up the {0} from the {1}",
    "take-out": "take the {0} out of the {1}",
    "place": "place the {0} on the {1}",
    "put-in": "put the {0} in the {1}",
    "open-drawer": "open the {0}",
    "close-drawer": "close the {0}",
}
# The actions of the libero domain beyond the built-in ones (hwm/logic/assets/libero.pddl); kept apart so that the
# built-in policies' vocabularies (built from the templates above) stay as they are.
LIBERO_SENTENCE_TEMPLATES = {"turn-on": "turn on the {0}"}


def action_to_sentence(action: GroundAction) -> str:
    """The natural-language subtask for an action, e.g. 'put the butter 1 in the drawer 1'."""
    words = [a.replace("_", " ") for a in action.args]
    return (SENTENCE_TEMPLATES.get(action.name) or LIBERO_SENTENCE_TEMPLATES[action.name]).format(*words)


def sentence_to_action(sentence: str, problem: Problem) -> GroundAction | None:
    """Map a subtask sentence back to a ground action; ``None`` when it maps to none."""
    sentence = sentence.strip().rstrip(".")
    for act in problem.ground_actions():
        if action_to_sentence(act) == sentence:
            return act
    return None


# ----------------------------------------------------------------------------- generation
class _Distances:
    """Optimal steps-to-goal per state (A* + LM-cut), memoised; None if not found in budget."""

    def __init__(self, problem: Problem, budget: int = 5000):
        self.problem, self.budget = problem, budget
        self.plans: dict[frozenset[Atom], list[GroundAction] | None] = {}

    def __call__(self, state: frozenset[Atom]) -> int | None:
        found = self.plan(state)
        return None if found is None else len(found)

    def plan(self, state: frozenset[Atom]) -> list[GroundAction] | None:
        """An optimal plan from ``state`` (None if not found within the budget)."""
        if state not in self.plans:
            try:
                self.plans[state] = list(plan(self.problem, init=state, max_expansions=self.budget).actions)
            except PlanningFailed:
                self.plans[state] = None
        return self.plans[state]


def _corrupt(
    rng: random.Random, problem: Problem, add: frozenset[Atom], delete: frozenset[Atom]
) -> tuple[frozenset[Atom], frozenset[Atom]]:
    """Plausible but wrong effects: drop one, or swap in a wrong atom."""
    atoms = problem.candidate_atoms()
    add_, del_ = set(add), set(delete)
    target = add_ if (rng.random() < 0.5 and add_) or not del_ else del_
    if rng.random() < 0.4 and len(target) > 1:
        target.discard(rng.choice(sorted(target)))
    else:
        if target:
            target.discard(rng.choice(sorted(target)))
        target.add(rng.choice([x for x in atoms if x not in add and x not in delete]))
    return frozenset(add_), frozenset(del_)


def traces_for_plan(
    problem: Problem,
    actions: Sequence[GroundAction],
    rng: random.Random,
    negatives_per_step: int = 3,
    source: str = "",
    language: bool = True,
    optimal: bool = True,
    state_dropout: float = 0.0,
    detours: float = 0.0,
) -> Iterator[TraceRecord]:
    """Records for one solved problem: a search and a judge record per step, negatives, plan.

    With ``optimal`` the plan's remaining length is the steps-left label; otherwise (e.g. an
    episode's executed plan) it is recomputed by the planner. With probability ``state_dropout`` a
    search record's prompt shows the state with 10-40% of its atoms removed while the completion
    stays the true step: this teaches the model to plan from incomplete state labels.

    With probability ``detours`` per step, the records also leave the plan: a random applicable
    action other than the plan's is taken, and a search record and an "ok" judge record are written
    from the state it reaches, labelled with the first step of an optimal plan from there. A search
    visits such off-plan states all the time (a sampled detour, a beam's second choice); a model
    trained only on states of optimal plans has never seen them and wanders (seen in its searches).
    """
    dist = _Distances(problem)
    state = problem.init
    ground = problem.ground_actions()
    meta = {"source": source or problem.name, "plan_length": len(actions)}
    on_plan = [state]  # X_0 .. X_M along the plan
    for action in actions:
        on_plan.append(action.apply(on_plan[-1]))
    plan_states = frozenset(on_plan)
    for k, action in enumerate(actions):
        nxt = on_plan[k + 1]
        left = len(actions) - k - 1
        if not optimal and dist(nxt) is not None:
            left = dist(nxt)
        shown, dropped = state, 0
        if state_dropout and rng.random() < state_dropout:
            atoms = sorted(state)
            dropped = max(1, round(len(atoms) * rng.uniform(0.1, 0.4)))
            shown = frozenset(atoms) - frozenset(rng.sample(atoms, dropped))
        yield TraceRecord("search", search_prompt(problem, shown), search_completion(problem, action, nxt),
                          {**meta, "step": k, "left": left, "dropped": dropped})
        yield TraceRecord(
            "judge", judge_prompt(problem, state, format_action(action), action.add, action.delete),
            f" verdict: ok | left: {left} | progress: {progress(problem, nxt)}",
            {**meta, "step": k, "verdict": "ok"},
        )
        if detours and rng.random() < detours:
            yield from _detour_records(problem, state, plan_states, ground, dist, rng, meta, k)
        for n in range(negatives_per_step):
            # The first negative of a step is always a near miss that is not applicable: the mistakes a
            # model makes are of that kind (the right verb on the wrong object, an action of the
            # previous or next step), and uniform ones are too easy to teach the judge preconditions.
            kind = "near-miss" if n == 0 else rng.choice(("inapplicable", "detour", "inconsistent"))
            if kind in ("inapplicable", "near-miss"):
                bad = [a for a in ground if not a.applicable(state)]
                if kind == "near-miss":
                    near = [a for a in bad if a.name == action.name or set(a.args) & set(action.args)
                            or a.applicable(nxt) or (k and a.key == actions[k - 1].key)]
                    bad = near or bad
                if bad:
                    a = rng.choice(bad)
                    failed = " ".join(
                        format_atom(x) if hold else f"(not {format_atom(x)})"
                        for x, hold in a.missing_preconditions(state)
                    )
                    # Its "next state" is what a careless model would predict: the effects applied.
                    yield TraceRecord(
                        "judge", judge_prompt(problem, state, format_action(a), a.add, a.delete),
                        f" verdict: inapplicable | failed: {failed}",
                        {**meta, "step": k, "verdict": "inapplicable"},
                    )
                continue
            if kind == "detour":
                others = [a for a in ground if a.applicable(state) and a.key != action.key]
                rng.shuffle(others)
                for a in others[:3]:
                    a_next = a.apply(state)
                    d = dist(a_next)
                    if d is not None and d > left:  # strictly worse than the plan: a detour
                        yield TraceRecord(
                            "judge", judge_prompt(problem, state, format_action(a), a.add, a.delete),
                            f" verdict: detour | left: {d} | progress: {progress(problem, a_next)}",
                            {**meta, "step": k, "verdict": "detour"},
                        )
                        break
                continue
            wrong_add, wrong_del = _corrupt(rng, problem, action.add, action.delete)
            changed = (wrong_add ^ action.add) | (wrong_del ^ action.delete)
            diff = " ".join(format_atom(x) for x in sorted(changed))
            yield TraceRecord(
                "judge", judge_prompt(problem, state, format_action(action), wrong_add, wrong_del),
                f" verdict: inconsistent | wrong: {diff}",
                {**meta, "step": k, "verdict": "inconsistent"},
            )
        state = nxt
    head = header(problem, problem.init)
    yield TraceRecord("plan", head + "<plan>", " " + " ".join(format_action(a) for a in actions),
                      {**meta, "style": "symbolic"})
    if language:
        sentences = " ".join(f"{i}. {action_to_sentence(a)}." for i, a in enumerate(actions, 1))
        yield TraceRecord("plan", head + "<subtasks>", " " + sentences, {**meta, "style": "language"})


def _detour_records(problem: Problem, state: frozenset[Atom], plan_states: frozenset[frozenset[Atom]],
                    ground: Sequence[GroundAction], dist: _Distances, rng: random.Random, meta: dict,
                    step: int) -> Iterator[TraceRecord]:
    """Search + judge records from the state one off-plan action leads to (see ``detours``)."""
    off_states = [a.apply(state) for a in ground if a.applicable(state)]
    off_states = [s for s in off_states if s not in plan_states]  # an undo would land back on the plan
    if not off_states:
        return
    off = rng.choice(off_states)
    recovery = dist.plan(off)
    if not recovery:  # unsolvable within the budget, or already at the goal
        return
    b, nxt = recovery[0], recovery[0].apply(off)
    left = len(recovery) - 1
    info = {**meta, "step": step, "left": left, "detour": True}
    yield TraceRecord("search", search_prompt(problem, off), search_completion(problem, b, nxt),
                      {**info, "dropped": 0})
    yield TraceRecord("judge", judge_prompt(problem, off, format_action(b), b.add, b.delete),
                      f" verdict: ok | left: {left} | progress: {progress(problem, nxt)}",
                      {**info, "verdict": "ok"})


def write_jsonl(records: Iterable[TraceRecord], path: str | Path) -> int:
    from hwm.fileio import atomic_path

    n = 0
    with atomic_path(path, keep_suffix=False) as tmp, tmp.open("w") as f:  # never half a file under the name
        for r in records:
            f.write(r.to_json() + "\n")
            n += 1
    return n


def read_jsonl(path: str | Path) -> list[TraceRecord]:
    from hwm.errors import HwmError

    records = []
    with Path(path).open() as f:
        for i, line in enumerate(f, 1):
            try:
                d = json.loads(line)
                if d["kind"] not in KINDS:
                    raise ValueError(f"unknown kind {d['kind']!r}")
                records.append(TraceRecord(d["kind"], d["prompt"], d["completion"], d.get("meta", {})))
            except (ValueError, KeyError, TypeError) as err:
                raise HwmError(f"{path}:{i}: malformed trace record: {err}") from None
    return records
