import pytest

from hwm.errors import CodecError, DomainError
from hwm.logic import builtin_domain, load_domain, load_problem, plan, problem_to_pddl
from hwm.tasks import load_task


def test_builtin_domain_parses_with_sorted_literals():
    d = builtin_domain()
    pick = d.actions["pick"]
    assert [v for v, _ in pick.parameters] == ["?o", "?s"]
    assert [lit.predicate for lit in pick.precondition] == sorted(lit.predicate for lit in pick.precondition)


def test_problem_export_and_reimport_round_trip(tmp_path):
    problem = load_task("loho/t5").problem()
    path = tmp_path / "t5.pddl"
    path.write_text(problem_to_pddl(problem))
    again = load_problem(path, builtin_domain())
    assert again.init == problem.init and again.goal == problem.goal and again.objects == problem.objects
    assert len(plan(again)) == 7


def test_malformed_domain_names_file_and_line(tmp_path):
    bad = tmp_path / "bad.pddl"
    bad.write_text("(define (domain x)\n (:requirements :strips)\n (:predicates (p ?a)\n"
                   " (:action a :parameters (?x) :precondition (p ?x) :effect (not (p ?x))))\n")
    with pytest.raises(DomainError, match=r"bad.pddl: malformed PDDL.*line 4"):
        load_domain(bad)
    # The pddl library leaves sys.tracebacklimit at 0 after a failed parse; later tracebacks must keep their frames.
    import sys

    assert getattr(sys, "tracebacklimit", None) is None


def test_unsupported_construct_is_named(tmp_path):
    bad = tmp_path / "or.pddl"
    bad.write_text("(define (domain x) (:requirements :strips :disjunctive-preconditions)\n"
                   " (:predicates (p) (q))\n"
                   " (:action a :parameters () :precondition (or (p) (q)) :effect (p)))\n")
    with pytest.raises(DomainError, match="action a precondition: unsupported construct"):
        load_domain(bad)


def test_missing_file():
    with pytest.raises(DomainError, match="not found"):
        load_domain("/nonexistent/domain.pddl")


def test_problem_with_unknown_object(tmp_path):
    path = tmp_path / "p.pddl"
    path.write_text("(define (problem p) (:domain tabletop) (:objects b - movable t - surface)\n"
                    " (:init (on b t) (on c t)) (:goal (and (grasped b))))\n")
    with pytest.raises(CodecError, match="unknown object 'c'"):
        load_problem(path, builtin_domain())


def test_a_pddl_file_that_is_not_utf8_is_refused(tmp_path):
    path = tmp_path / "p.pddl"
    path.write_bytes(b"(define (problem p\xff))")
    with pytest.raises(DomainError, match=r"p.pddl: not UTF-8 text \(byte 0xff"):
        load_problem(path, builtin_domain())
