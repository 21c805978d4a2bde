import pytest
from hypothesis import given
from hypothesis import strategies as st

from hwm.errors import CodecError
from hwm.logic import format_plan, format_state, parse_action, parse_atom, parse_plan, parse_state
from hwm.logic.codec import EMPTY_STATE, format_atom, parse_action_ref
from hwm.logic.core import Atom
from hwm.tasks import load_task

names = st.from_regex(r"[a-z][a-z0-9_-]{0,10}", fullmatch=True)
atoms = st.builds(Atom, names, st.lists(names, max_size=3).map(tuple))


@given(atoms)
def test_atom_round_trip(atom):
    assert parse_atom(format_atom(atom)) == atom


@given(st.frozensets(atoms, max_size=8))
def test_state_round_trip_and_canonical(state):
    text = format_state(state)
    assert parse_state(text) == state
    assert format_state(parse_state(text)) == text  # canonical form is a fixed point


@given(st.lists(atoms, min_size=1, max_size=8, unique=True))
def test_state_order_does_not_matter(atom_list):
    shuffled = " ".join(format_atom(a) for a in atom_list)
    assert parse_state(shuffled) == frozenset(atom_list)


def test_plan_round_trip_on_a_real_task():
    spec = load_task("loho/t5")
    problem = spec.problem()
    actions = spec.reference_actions()
    text = format_plan(actions)
    assert parse_plan(text, problem) == actions
    assert parse_action("(close-drawer drawer_1)", problem).name == "close-drawer"


def test_empty_state():
    assert format_state([]) == EMPTY_STATE
    assert parse_state(EMPTY_STATE) == frozenset()


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "empty"),
        ("on butter_1 table", "expected '\\('"),
        ("(on butter_1 table", "expected ' ' or '\\)'"),
        ("(on  butter_1 table)", "expected a name"),
        ("(On butter_1 table)", "names are lower case"),
        ("(on butter_1 table)(handempty)", "one space between terms"),
        ("(on butter_1 table) ", "expected '\\('"),
        ("(on butter_1 table) (on butter_1 table)", "duplicate atom"),
        ("()", "expected a name"),
    ],
)
def test_malformed_state_is_rejected_with_column(text, message):
    with pytest.raises(CodecError, match=message) as err:
        parse_state(text)
    if text:
        assert "column" in str(err.value)


def test_validation_against_a_problem():
    problem = load_task("loho/t1").problem()
    with pytest.raises(CodecError, match="unknown object 'buter_1'.*did you mean 'butter_1'"):
        parse_state("(on buter_1 table)", problem)
    with pytest.raises(CodecError, match="unknown predicate"):
        parse_state("(inside butter_1 drawer_1)", problem)
    with pytest.raises(CodecError, match="takes 2 arguments"):
        parse_state("(on butter_1)", problem)
    with pytest.raises(CodecError, match="must be a container"):
        parse_state("(in butter_1 table)", problem)
    with pytest.raises(CodecError, match="unknown action 'pick-up'"):
        parse_plan("(pick-up butter_1 table)", problem)
    with pytest.raises(CodecError, match="expected exactly one action"):
        parse_action_ref("(pick a b) (pick c d)")
