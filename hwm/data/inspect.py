"""``hwm data inspect``: a summary of a dataset and a contact sheet of one episode's keyframes."""

from __future__ import annotations

import json
import textwrap
from collections import Counter
from pathlib import Path

import numpy as np

from hwm.data.lerobot_format import DatasetError, DatasetReader


def inspect_dataset(root: str | Path, episode: int = 0, png: Path | None = None) -> str:
    """The summary; a :class:`DatasetError` (one line, naming the file) for a missing, truncated or
    malformed file, before anything is written."""
    from hwm.data.upgrade import check_layout

    r = DatasetReader(root)
    r.verify()
    deviations = check_layout(root)
    if not 0 <= episode < len(r):
        raise DatasetError(f"{r.root} has no episode {episode} (it has {len(r)})")
    eps = r.episodes
    tasks = Counter(e["hwm"].get("task", e["tasks"][0]) for e in eps)
    success = [e["hwm"].get("success") for e in eps if "success" in e["hwm"]]
    imperfect = sum(bool(e["hwm"].get("imperfect")) for e in eps)
    lines = [
        f"dataset {r.root}",
        f"  episodes {len(eps)}, frames {r.info['total_frames']}, fps {r.fps}, cameras {', '.join(r.cameras)}",
        f"  tasks {len(tasks)}: " + ", ".join(f"{t} ×{n}" for t, n in sorted(tasks.items())),
        f"  expert success {sum(success)}/{len(success)}" if success else "  no outcome recorded",
        f"  imperfect (missed grasp + retry) episodes: {imperfect}",
    ]
    report = Path(root) / "meta/annotation_report.json"
    if report.is_file():
        try:
            rep = json.loads(report.read_text())
        except json.JSONDecodeError as err:
            raise DatasetError(f"{report}: malformed JSON: {err}") from None
        lines.append(f"  label agreement after replay: {100 * rep['agreement']:.2f}% of {rep['frames']} frames "
                     f"({len(rep['disagreements'])} disagreements listed)")
    else:
        lines.append("  labels not yet checked by replay (run `hwm data annotate`)")
    if deviations:
        lines.append(f"  deviates from the LeRobot v3 layout ({len(deviations)}; `hwm data upgrade {root}` fixes "
                     "the metadata):")
        lines += [f"    - {d}" for d in deviations]
    else:
        lines.append("  LeRobot v3 layout: metadata as LeRobot writes it")
    png = png or Path(root) / f"contact_sheet_{episode}.png"
    contact_sheet(r, episode, png)
    lines.append(f"  contact sheet of episode {episode}: {png}")
    return "\n".join(lines)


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
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png
