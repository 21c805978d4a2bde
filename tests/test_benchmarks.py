"""Every benchmark group runs against the shipped checkpoints in its quick mode: a change that breaks a benchmark
fails here (what is checked is that the rows are well formed, not how fast anything is)."""

import math
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))

from run import groups  # noqa: E402  (benchmarks/ is not a package)


def test_the_groups_are_found():
    assert {"logic", "sim", "data", "lwm", "vwm", "vla", "runtime", "profile"} <= set(groups())


@pytest.mark.parametrize("group", groups())
def test_a_benchmark_group_runs_in_quick_mode(group, monkeypatch):
    import importlib

    monkeypatch.chdir(BENCHMARKS.parent)  # the groups read checkpoints/tiny relative to the repository
    rows = importlib.import_module(f"bench_{group}").rows(quick=True)
    assert rows, group
    for row in rows:
        assert {"name", "value"} <= set(row), row
        if isinstance(row["value"], float | int):
            assert math.isfinite(row["value"]), row
        else:
            assert row["value"] != "n/a", f"{group}: {row}"  # the shipped checkpoints are there
