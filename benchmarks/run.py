"""Run every benchmark and print one table.

    python benchmarks/run.py               # all groups
    python benchmarks/run.py logic sim     # some groups
    python benchmarks/run.py --list
    python benchmarks/run.py --markdown vla runtime   # a Markdown table (the README's speed table)

Each ``benchmarks/bench_<group>.py`` defines ``rows(quick: bool) -> list[Row]``. Speeds are measured
in one process, one after another, so ratios within a run are comparable; absolute numbers on a
shared 2-core machine are noisy.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def groups() -> list[str]:
    return sorted(p.stem.removeprefix("bench_") for p in HERE.glob("bench_*.py"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("groups", nargs="*", help=f"groups to run (default: all of {groups()})")
    ap.add_argument("--list", action="store_true", help="list the groups and exit")
    ap.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    ap.add_argument("--json", type=Path, help="also write the rows as JSON to this file")
    ap.add_argument("--markdown", action="store_true",
                    help="print a Markdown table (with the machine and the command) instead of the rich table")
    args = ap.parse_args(argv)
    if args.list:
        print("\n".join(groups()))
        return 0
    chosen = args.groups or groups()
    unknown = sorted(set(chosen) - set(groups()))
    if unknown:
        ap.error(f"unknown group(s) {unknown}; choose from {groups()}")
    from rich.console import Console
    from rich.table import Table

    table = Table(title="hwm benchmarks")
    for col in ("group", "benchmark", "value", "unit", "note"):
        table.add_column(col, justify="right" if col == "value" else "left")
    all_rows = []
    for g in chosen:
        t0 = time.perf_counter()
        mod = importlib.import_module(f"bench_{g}")
        for row in mod.rows(quick=args.quick):
            row = {"group": g, **row}
            all_rows.append(row)
            value = row["value"]
            shown = f"{value:.4g}" if isinstance(value, float) else str(value)
            table.add_row(g, row["name"], shown, row.get("unit", ""), row.get("note", ""))
        print(f"[{g}] done in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    if args.markdown:
        print(markdown(all_rows, " ".join(["python benchmarks/run.py", *(sys.argv[1:] if argv is None else argv)])))
    else:
        Console(width=150).print(table)
    if args.json:
        args.json.write_text(json.dumps(all_rows, indent=2))
    return 0


def machine() -> str:
    """CPU model and core count, for the caption of a speed table."""
    import os
    import platform

    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores"


def markdown(rows: list[dict], command: str) -> str:
    from hwm import __version__

    lines = [f"Measured with hwm {__version__}, `{command}`, on {machine()}:", "",
             "| group | benchmark | value | unit | note |", "|---|---|---|---|---|"]
    for r in rows:
        value = f"{r['value']:.4g}" if isinstance(r["value"], float) else str(r["value"])
        lines.append(f"| {r['group']} | {r['name']} | {value} | {r.get('unit', '')} | {r.get('note', '')} |")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
