"""Table 1 of the paper as Markdown (Q-Score / Success per task and on average, best in bold) and a
bar chart of the averages."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def write_table(results: dict[str, Any]) -> str:
    rows = results["methods"]
    tasks = results["tasks"]
    short = [t.split("/")[-1].upper() for t in tasks]
    lines = ["| Method | " + " | ".join(short) + " | Average |", "|---" * (len(tasks) + 2) + "|"]

    def best(values: list[float]) -> float:
        return max(values) if values else -1.0

    cols: dict[str, tuple[float, float]] = {}
    for t in tasks:
        vals = [r["tasks"][t] for r in rows.values() if t in r["tasks"]]
        cols[t] = (best([v["q_score"] for v in vals]), best([v["success"] for v in vals]))
    avg_best = (best([r["q_score"] for r in rows.values()]), best([r["success"] for r in rows.values()]))

    def cell(q: float, s: float, bq: float, bs: float) -> str:
        qs = f"{100 * q:.1f}"
        ss = f"{100 * s:.1f}"
        qs = f"**{qs}**" if abs(q - bq) < 1e-9 else qs
        ss = f"**{ss}**" if abs(s - bs) < 1e-9 else ss
        return f"{qs} / {ss}"

    for name, r in rows.items():
        cells = []
        for t in tasks:
            v = r["tasks"].get(t)
            cells.append(cell(v["q_score"], v["success"], *cols[t]) if v else "–")
        cells.append(cell(r["q_score"], r["success"], *avg_best))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    n = {v["episodes"] for r in rows.values() for v in r["tasks"].values()}
    lines.append("")
    lines.append(f"Q-Score / Success rate (%), {', '.join(map(str, sorted(n)))} episodes per cell "
                 f"({results.get('split', 'eval').upper()} seeds from {results['first_seed']}).")
    return "\n".join(lines) + "\n"


def write_chart(results: dict[str, Any], path: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = results["methods"]
    names = list(rows)
    x = range(len(names))
    fig, ax = plt.subplots(figsize=(max(5, 1.3 * len(names)), 3.5))
    w = 0.38
    ax.bar([i - w / 2 for i in x], [100 * rows[n]["q_score"] for n in names], w, label="Q-Score")
    ax.bar([i + w / 2 for i in x], [100 * rows[n]["success"] for n in names], w, label="Success rate")
    ax.set_xticks(list(x), names, rotation=20, ha="right")
    ax.set_ylabel("%")
    ax.set_ylim(0, 100)
    ax.set_title("Average over " + ", ".join(t.split("/")[-1] for t in results["tasks"]))
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
