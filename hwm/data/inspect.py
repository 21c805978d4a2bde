"""``hwm data inspect``: a summary of a dataset and a contact sheet of one episode's keyframes."""

from __future__ import annotations

import textwrap
from collections import Counter
from pathlib import Path

import numpy as np

from hwm.data.lerobot_format import DatasetError, DatasetReader
from hwm.fileio import atomic_path


def inspect_dataset(root: str | Path, episode: int = 0, png: Path | None = None) -> str:
    """The summary; a :class:`DatasetError` (one line, naming the file) for a missing, truncated or
    malformed file (info.json typed, every data file's row count against the episodes table, the
    annotation report's shape) or an episode the dataset does not have, before anything is written."""
    from hwm.data.report import read_report, stale_episodes
    from hwm.data.upgrade import check_layout

    r = DatasetReader(root)
    if not isinstance(episode, int) or not 0 <= episode < len(r):
        raise DatasetError(f"{r.root} has no episode {episode} (it has {len(r)}: 0..{len(r) - 1})")
    r.verify()
    deviations = check_layout(root)
    rep = read_report(root)
    eps = r.episodes
    lengths = [int(e["length"]) for e in eps]  # = the data files' row counts (verify checked them)
    tasks = Counter(e["hwm"].get("task", e["tasks"][0]) for e in eps)
    success = [e["hwm"].get("success") for e in eps if "success" in e["hwm"]]
    imperfect = sum(bool(e["hwm"].get("imperfect")) for e in eps)
    lines = [
        f"dataset {r.root}",
        f"  episodes {len(eps)}, frames {sum(lengths)}, fps {r.fps}, cameras {', '.join(r.cameras)}",
        f"  tasks {len(tasks)}: " + ", ".join(f"{t} ×{n}" for t, n in sorted(tasks.items())),
        f"  expert success {sum(success)}/{len(success)}" if success else "  no outcome recorded",
        f"  imperfect (missed grasp + retry) episodes: {imperfect}",
    ]
    if rep is None:
        lines.append("  labels not yet checked by replay (run `hwm data annotate`)")
    elif rep["agreement"] is None:
        lines.append(f"  label agreement after replay: no recorded labels compared ({rep['frames']} frames)")
    else:
        lines.append(f"  label agreement after replay: {100 * rep['agreement']:.2f}% of {rep['frames']} frames "
                     f"({len(rep['disagreements'])} disagreements listed)" + _coverage(rep, lengths, eps))
        stale = stale_episodes(rep, lengths)
        if stale:
            lines.append(f"    stale for episodes {stale[:10]}{' ...' if len(stale) > 10 else ''}: their data changed "
                         f"since they were replayed (rerun `hwm data annotate {root}`)")
    if deviations:
        lines.append(f"  deviates from the LeRobot v3 layout ({len(deviations)}; `hwm data upgrade {root}` fixes "
                     "the metadata):")
        lines += [f"    - {d}" for d in deviations]
    else:
        lines.append("  LeRobot v3 layout: metadata as LeRobot writes it")
    png = png or Path(root) / f"contact_sheet_{episode}.png"
    contact_sheet(r, episode, Path(png))
    lines.append(f"  contact sheet of episode {episode}: {png}")
    return "\n".join(lines)


def _coverage(rep: dict, lengths: list[int], eps: list[dict]) -> str:
    """How much of the dataset the report covers, when not all of it."""
    per = rep.get("per_episode")
    if per is not None:
        missing = len(lengths) - len(per)
        return f", {len(per)} of {len(lengths)} episodes replayed" if missing > 0 else ""
    # An older report has only totals: compare its frames with those of the replayable episodes.
    replayable = sum(n for n, e in zip(lengths, eps, strict=True) if not e["hwm"].get("recovery"))
    return f"; the report covers {rep['frames']} of {replayable} frames" if rep["frames"] != replayable else ""


def contact_sheet(r: DatasetReader, episode: int, png: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = np.flatnonzero(np.asarray(r.column(episode, "logic.keyframe"), dtype=bool))
    frames = [0, *keys.tolist()]
    actions = r.column(episode, "logic.action")
    cams = r.cameras
    videos = {c: r.video(episode, c) for c in cams}
    fig, axes = plt.subplots(len(cams), len(frames), figsize=(2.2 * len(frames), 2.4 * len(cams)), squeeze=False)
    for j, t in enumerate(frames):
        for i, c in enumerate(cams):
            ax = axes[i, j]
            ax.imshow(videos[c][t])
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                title = "start" if j == 0 else f"after {actions[t]}"
                ax.set_title(textwrap.fill(title, 26), fontsize=7)
            if j == 0:
                ax.set_ylabel(c.split(".")[-1], fontsize=8)
    meta = r.episodes[episode]
    fig.suptitle(f"episode {episode}: {meta['tasks'][0]} (seed {meta['hwm'].get('seed')})", fontsize=9)
    fig.tight_layout()
    with atomic_path(png) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return png
