"""Planning with the logical world model: beam search over M_L^search proposals ranked by M_L^eval.

Each step, every beam asks M_L^search for K sampled continuations of its ``<propose>`` prompt;
each is parsed with the strict codec (unparseable or ill-typed output is a rejected candidate,
never a crash) into an action and its effects, giving the predicted next state
X' = (X \\ del) ∪ add. M_L^eval then judges every candidate: the beam score adds log P(ok) and
subtracts the predicted steps left. A plan ends when the goal holds in a predicted state.

Options: ``verifier=True`` puts the symbolic layer in the loop (candidates whose action is not
applicable in the predicted state, or whose effects are wrong, are rejected); the paper's model
runs without it. ``use_judge=False`` ranks by how many samples agree instead. Greedy decoding is
``beam_width=1, proposals=1, temperature=0``.
"""

from __future__ import annotations

import heapq
import itertools
import math
import re
import time
from dataclasses import dataclass, field

from hwm.data.traces import apply_effects, judge_prompt, search_prompt
from hwm.errors import HwmError
from hwm.logic.codec import EMPTY_STATE, format_action, format_atom, parse_action, parse_state
from hwm.logic.core import Atom, GroundAction, Problem
from hwm.models.lwm.modeling_lwm import LogicalWorldModel
from hwm.models.lwm.search_config import SearchConfig  # defined without torch; importable from here too


@dataclass
class Node:
    state: frozenset[Atom]
    actions: list[GroundAction] = field(default_factory=list)
    states: list[frozenset[Atom]] = field(default_factory=list)
    judgements: list[dict] = field(default_factory=list)
    logp: float = 0.0  # summed over the path
    cost: float = 0.0  # estimated cost to go from this node's state

    @property
    def score(self) -> float:
        return self.logp - self.cost


@dataclass
class LwmPlan:
    actions: list[GroundAction]
    states: list[frozenset[Atom]]  # predicted X_0 .. X_M
    judgements: list[dict]
    reached_goal: bool  # in the model's predicted states
    seconds: float
    proposals: int
    rejected: int
    reason: str = ""
    restarts: int = 0  # searches that did not reach the goal (SearchConfig.restarts, best_of)


_NEGATED = re.compile(r"\(not (\([^()]*\))\)")


def parse_because(text: str, problem: Problem) -> tuple[frozenset[Atom], frozenset[Atom]]:
    """``(on a b) (not (closed d))`` → (atoms that must hold, atoms that must not); raises HwmError."""
    negated = " ".join(_NEGATED.findall(text))
    positive = " ".join(_NEGATED.sub(" ", text).split())
    return parse_state(positive or EMPTY_STATE, problem), parse_state(negated or EMPTY_STATE, problem)


def consistent(because: str, problem: Problem, state: frozenset[Atom], delete: frozenset[Atom]) -> bool:
    """Whether a proposal's own claims (its ``because`` text and ``del`` atoms) hold in ``state``
    (see ``SearchConfig.self_consistent``): nothing it claims is missing from or contradicts the state."""
    return believed_state(because, problem, state, delete) == state


def believed_state(because: str, problem: Problem, state: frozenset[Atom], delete: frozenset[Atom]
                   ) -> frozenset[Atom] | None:
    """For a possibly incomplete ``state``: the state completed with the proposal's claimed atoms,
    or None when a claim contradicts it (see ``SearchConfig.incomplete_state``)."""
    try:
        must, must_not = parse_because(because, problem)
    except HwmError:
        return None
    if must_not & state:
        return None
    claimed = (must | delete) - state
    # A state estimator that misses an atom misses what it says about an object; a claim about an object the
    # state already describes ((grasped a) beside (on a table)) is an invention, not a hidden fact.
    described = {a.args[0] for a in state if a.args}
    if any(a.args and a.args[0] in described for a in claimed):
        return None
    return state | claimed


def proposal_fields(text: str) -> dict[str, str]:
    """``because: ... | action: X | add: ... | del: ...`` → {field: value}; raises HwmError."""
    fields: dict[str, str] = {}
    for part in text.split(" | "):
        key, sep, value = part.strip().partition(": ")
        if not sep:
            raise HwmError(f"malformed proposal field {part!r}")
        fields[key] = value.strip()
    for key in ("action", "add", "del"):
        if key not in fields:
            raise HwmError(f"proposal lacks {key!r}")
    return fields


def parse_proposal(text: str, problem: Problem) -> tuple[GroundAction, frozenset[Atom], frozenset[Atom]]:
    """``action: X | because: ... | add: ... | del: ...`` → (action, add, del); raises HwmError."""
    return _parse_fields(proposal_fields(text), problem)


def _parse_fields(fields: dict[str, str], problem: Problem) -> tuple[GroundAction, frozenset[Atom], frozenset[Atom]]:
    action = parse_action(fields["action"], problem)
    return action, parse_state(fields["add"], problem), parse_state(fields["del"], problem)


def plan_with_lwm(model: LogicalWorldModel, problem: Problem, init: frozenset[Atom] | None = None,
                  cfg: SearchConfig | None = None) -> LwmPlan:
    """Search for a plan; on failure restart with fresh seeds (``cfg.restarts``). Time and counts add up."""
    cfg = cfg or SearchConfig()  # its fields were checked when it was built (best_of >= 1, ...)
    t0 = time.perf_counter()
    props = rejected = failed = found = 0
    out = best = None
    for r in range(max(0, cfg.restarts) + cfg.best_of):
        changes: dict = {"seed": cfg.seed + 104_729 * r} if r else {}
        if r and cfg.restart_proposals:
            changes["proposals"] = cfg.restart_proposals
        if best is not None:  # only a shorter plan can win now
            changes["max_steps"] = max(0, len(best.actions) - 1)  # 0: nothing shorter to search for
        run = SearchConfig(**{**cfg.__dict__, **changes}) if changes else cfg
        search = _best_first if run.strategy == "best-first" else _search
        out = search(model, problem, init, run) if run.max_steps > 0 else None
        if out is None:
            break
        props, rejected = props + out.proposals, rejected + out.rejected
        if out.reached_goal:
            found += 1
            if best is None or len(out.actions) < len(best.actions):
                best = out
            if found >= cfg.best_of:
                break
        else:
            failed += 1
            if best is None and failed > cfg.restarts:
                break
    result = best if best is not None else out
    assert result is not None
    result.seconds, result.proposals, result.rejected = time.perf_counter() - t0, props, rejected
    result.restarts = failed if best is not None else failed - 1  # failed searches besides the one returned
    return result


def _search(model: LogicalWorldModel, problem: Problem, init: frozenset[Atom] | None,
            cfg: SearchConfig) -> LwmPlan:
    t0 = time.perf_counter()
    start = problem.init if init is None else init
    root = Node(start, states=[start])
    beams = [root]
    n_props = n_rejected = 0
    visited: set[frozenset[Atom]] = {start}
    reserve: list[Node] = []  # ranked alternatives not kept in the beam, newest step first
    constrain = cfg.constrain_objects and hasattr(model, "absent_object_tokens")
    banned = model.absent_object_tokens(sorted(problem.objects)) if constrain else None
    for depth in range(cfg.max_steps):
        prompts = [search_prompt(problem, b.state) for b in beams]
        children: list[tuple[Node, GroundAction, frozenset[Atom], int]] = []
        effects: list[tuple[frozenset[Atom], frozenset[Atom], int]] = []  # add, del, atoms believed
        for attempt in range(1 + cfg.resample):
            outs = model.generate(prompts, num_samples=cfg.proposals, temperature=cfg.temperature + 0.3 * attempt,
                                  max_new_tokens=80, stop_word="missing", seed=cfg.seed + depth + 7919 * attempt,
                                  bad_words_ids=banned, **_reason_atoms(cfg, beams))
            n_props_step, n_rej_step = _collect(outs, beams, problem, cfg, visited, children, effects)
            n_props += n_props_step
            n_rejected += n_rej_step
            if children or (cfg.temperature == 0.0 and cfg.proposals == 1):
                break  # greedy decoding would only repeat itself
        if cfg.avoid_revisits:  # alternatives set aside earlier may have been reached since
            reserve = [n for n in reserve if n.state not in visited]
        if not children and cfg.backtrack and reserve:
            beams, reserve = reserve[: cfg.beam_width], reserve[cfg.beam_width:]
            visited.update(n.state for n in beams)
            continue
        if not children:
            return _finish(beams[0], False, t0, n_props, n_rejected, f"no usable proposal at step {depth + 1}")
        nodes = _judge_children(model, problem, cfg, children, effects)
        nodes.sort(key=lambda n: n.score, reverse=True)
        done = [n for n in nodes if problem.goal <= n.state]
        if done:
            return _finish(done[0], True, t0, n_props, n_rejected)
        unique: dict[frozenset[Atom], Node] = {}
        for n in nodes:  # best first: two beams reaching one state keep only the better path
            unique.setdefault(n.state, n)
        ranked = list(unique.values())  # (with avoid_revisits, _collect already dropped visited states)
        beams, reserve = ranked[: cfg.beam_width], ranked[cfg.beam_width:] + reserve
        visited.update(n.state for n in beams)
    return _finish(beams[0], False, t0, n_props, n_rejected, f"no plan within {cfg.max_steps} steps")


def _best_first(model: LogicalWorldModel, problem: Problem, init: frozenset[Atom] | None,
                cfg: SearchConfig) -> LwmPlan:
    """Best-first tree search over M_L^search proposals, ranked by the same score as the beam search."""
    t0 = time.perf_counter()
    start = problem.init if init is None else init
    root = Node(start, states=[start])
    tie = itertools.count()  # equal scores pop in the order they were pushed
    frontier: list[tuple[float, int, Node]] = [(-root.score, next(tie), root)]
    generated: set[frozenset[Atom]] = {start}  # a state reached twice keeps only its first (best-ranked) path
    n_props = n_rejected = 0
    best = root
    constrain = cfg.constrain_objects and hasattr(model, "absent_object_tokens")
    banned = model.absent_object_tokens(sorted(problem.objects)) if constrain else None
    for round_ in range(cfg.expansions):
        batch: list[Node] = []
        while frontier and len(batch) < cfg.beam_width:
            node = heapq.heappop(frontier)[2]
            if len(node.actions) < cfg.max_steps:
                batch.append(node)
        if not batch:
            return _finish(best, False, t0, n_props, n_rejected, "search space exhausted")
        outs = model.generate([search_prompt(problem, b.state) for b in batch], num_samples=cfg.proposals,
                              temperature=cfg.temperature, max_new_tokens=80, stop_word="missing",
                              seed=cfg.seed + round_, bad_words_ids=banned, **_reason_atoms(cfg, batch))
        children: list = []
        effects: list = []
        p, r = _collect(outs, batch, problem, cfg, generated if cfg.avoid_revisits else set(), children, effects)
        n_props, n_rejected = n_props + p, n_rejected + r
        if not children:
            continue
        nodes = sorted(_judge_children(model, problem, cfg, children, effects), key=lambda n: n.score,
                       reverse=True)
        done = [n for n in nodes if problem.goal <= n.state]
        if done:
            return _finish(done[0], True, t0, n_props, n_rejected)
        for n in nodes:
            if n.state in generated:
                continue
            generated.add(n.state)
            heapq.heappush(frontier, (-n.score, next(tie), n))
            if n.score > best.score or best is root:
                best = n
    return _finish(best, False, t0, n_props, n_rejected, f"no plan within {cfg.expansions} expansion rounds")


def _reason_atoms(cfg: SearchConfig, nodes: list[Node]) -> dict:
    """``generate``'s ``reason_atoms`` argument when the search grounds reasons (SearchConfig.ground_reasons)."""
    if not (cfg.ground_reasons and cfg.self_consistent and not cfg.incomplete_state):
        return {}
    return {"reason_atoms": [[format_atom(a) for a in sorted(n.state)] for n in nodes]}


def _judge_children(model: LogicalWorldModel, problem: Problem, cfg: SearchConfig, children: list,
                    effects: list) -> list[Node]:
    """M_L^eval's score for every usable proposal: a Node whose score ranks it (higher is better)."""
    if cfg.use_judge:
        judged = model.judge([
            judge_prompt(problem, b.state, format_action(a), add, delete)
            for (b, a, _, _), (add, delete, _) in zip(children, effects, strict=True)
        ])
    nodes = []
    for k, (beam, action, nxt, votes) in enumerate(children):
        if cfg.use_judge:
            j = judged[k]
            logp = math.log(max(j.p_ok, 1e-9))
            left = float(j.left) if j.left is not None else float(len(problem.goal - nxt))
            info = {"p_ok": round(j.p_ok, 4), "verdict": j.verdict, "left": j.left, "votes": votes}
        else:
            logp, left = math.log(votes / cfg.proposals), 0.0
            info = {"votes": votes}
        cost = cfg.left_weight * left + cfg.goal_weight * len(problem.goal - nxt)
        logp -= cfg.believe_weight * effects[k][2]
        nodes.append(Node(nxt, [*beam.actions, action], [*beam.states, nxt], [*beam.judgements, info],
                          beam.logp + logp, cost))
    return nodes


def _collect(outs: list[list[str]], beams: list[Node], problem: Problem, cfg: SearchConfig,
             visited: set[frozenset[Atom]], children: list, effects: list) -> tuple[int, int]:
    """Parse one batch of proposals into ``children`` (merging duplicates as votes); returns
    (proposals, rejected)."""
    n_props = n_rejected = 0
    seen = {(id(b), format_action(a), add, delete): k
            for k, ((b, a, _, _), (add, delete, _)) in enumerate(zip(children, effects, strict=True))}
    for beam, texts in zip(beams, outs, strict=True):
        for text in texts:
            n_props += 1
            # Generation stops at the "missing" field (not needed to plan): drop what is left of it.
            text = text.split("| missing")[0].strip()
            try:
                fields = proposal_fields(text)
                action, add, delete = _parse_fields(fields, problem)
            except HwmError:
                n_rejected += 1
                continue
            base = beam.state
            because = fields.get("because", EMPTY_STATE)
            if cfg.self_consistent and cfg.incomplete_state:
                base = believed_state(because, problem, beam.state, delete)
                if base is None:
                    n_rejected += 1
                    continue
            elif cfg.self_consistent and not consistent(because, problem, beam.state, delete):
                n_rejected += 1
                continue
            if cfg.verifier and (not action.applicable(base) or add != action.add
                                 or delete != action.delete):
                n_rejected += 1
                continue
            key = (id(beam), format_action(action), add, delete)
            if key in seen:
                k = seen[key]
                children[k] = (*children[k][:3], children[k][3] + 1)
                continue
            nxt = apply_effects(base, add, delete)
            if cfg.avoid_revisits and nxt in visited:
                continue
            seen[key] = len(children)
            children.append((beam, action, nxt, 1))
            effects.append((add, delete, len(base - beam.state)))
    return n_props, n_rejected


def _finish(node: Node, reached: bool, t0: float, n_props: int, n_rejected: int, reason: str = "") -> LwmPlan:
    return LwmPlan(node.actions, node.states, node.judgements, reached, time.perf_counter() - t0,
                   n_props, n_rejected, reason)
