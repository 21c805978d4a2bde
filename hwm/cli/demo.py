"""``hwm demo``: the main job on the built-in default.

Runs H-WM on a LIBERO-LoHo task with the trained tiny components shipped in ``checkpoints/tiny``:
the state estimator reads the initial logical state from the image, the logical world model plans,
the visual world model gives each subtask's latent subgoal, and the guided VLA executes it while its
completion head says when to move on. It prints the plan and each subtask live, and writes a video,
the decision trace, a storyboard (``storyboard.png``: the agent view as each subtask begins and at the
end) and a one-task results table to ``--out``.

``--method expert`` runs the classical planner and the scripted expert instead (no learned part). Any other
method needs the trained components: a missing or unverifiable ``--checkpoints`` folder is an error, never a
quiet fallback to another method.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hwm.cli import args as types


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo", help="run H-WM on a LoHo task in the simulator with the shipped checkpoints (main job)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--task", default="loho/t1", help="task to run (default: loho/t1)")
    p.add_argument("--seed", type=types.seed, default=2_000_000, help="layout seed (default: the first EVAL seed)")
    p.add_argument("--method", default="hwm",
                   help="method to run (default: hwm; expert: the planner and scripted expert, no checkpoints; see "
                   "`hwm benchmark --list`)")
    p.add_argument("--checkpoints", default=types.default_checkpoints(),
                   help="folder of trained components with its manifest.json (default: checkpoints/tiny, shipped "
                   "in the repository; found from any folder of a clone's install)")
    p.add_argument("--out", type=types.output_dir, default=Path("runs/demo"),
                   help="output folder (default: runs/demo)")
    p.add_check(check_checkpoints, startup=True)
    p.set_defaults(func=run)


# Methods that run without trained components (hwm.runtime.methods: the classical planner and scripted expert).
NO_CHECKPOINTS = ("expert",)


def check_checkpoints(args: argparse.Namespace) -> str | None:
    """A method with learned parts needs a packaged checkpoints folder (its manifest.json lists and checksums
    each file); without one the demo stops rather than run something else."""
    if args.method in NO_CHECKPOINTS:
        return None
    folder = Path(args.checkpoints)
    how = ("the trained components ship in checkpoints/tiny of the hwm repository (run from its root or give "
           "--checkpoints PATH/checkpoints/tiny), or run without them: --method expert")
    if not folder.is_dir():
        return f"--checkpoints {folder}: no such folder; {how}"
    if not (folder / "manifest.json").is_file():
        return f"--checkpoints {folder}: no manifest.json, so its components cannot be verified; {how}"
    return None


def run(args: argparse.Namespace) -> int:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    import gymnasium as gym
    from rich.console import Console

    import hwm.sim  # noqa: F401
    from hwm.evaluation.harness import aggregate, episode_path
    from hwm.runtime.controller import run_episode
    from hwm.runtime.methods import build_method
    from hwm.sim.video import VideoWriter
    from hwm.tasks import load_task

    console = Console(highlight=False, soft_wrap=True)
    spec = load_task(args.task)
    console.print(f"[bold]{spec.name}[/bold] ({args.method}, seed {args.seed}): {spec.instruction}")
    name = args.method
    with console.status("loading components"):
        method = build_method(name, args.checkpoints)
    env = gym.make("hwm/Tabletop-v0", task=spec, image_size=128)
    path = episode_path(args.out, name, spec.name, args.seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    video = path.with_suffix(".mp4")
    board: list[tuple[str, object]] = []  # (subtask, agent view at its first control step)
    last: list = [None]  # the latest agent view: the end of the episode once it ran
    with VideoWriter(video, fps=20) as writer:
        def on_frame(obs: dict, text: str) -> None:
            writer.add([obs["observation.images.agentview"], obs["observation.images.wrist"]], text)
            subtask = text.split("\n", 1)[0]
            if not board or board[-1][0] != subtask:
                board.append((subtask, obs["observation.images.agentview"].copy()))
            last[0] = obs["observation.images.agentview"]

        result = run_episode(env, method, args.seed, trace=path.with_suffix(".jsonl"), on_frame=on_frame,
                             report=console.print)
    env.close()
    path.write_text(json.dumps(result.to_json(), indent=1))
    if last[0] is not None:
        verdict_text = f"end: Q-Score {result.q_score:.2f}, {result.control_steps} steps"
        save_storyboard([*board, (verdict_text, last[0])], args.out / "storyboard.png", spec.instruction)
    aggregate(args.out, [name], [spec.name], 1, args.seed)
    verdict = "[green]success[/green]" if result.success else "[red]failed[/red]"
    console.print(f"{verdict}: Q-Score {result.q_score:.2f}, {result.control_steps} control steps, "
                  f"{result.seconds:.1f} s")
    console.print((args.out / "table.md").read_text())
    console.print(f"video: {video}\ntrace: {path.with_suffix('.jsonl')}\ntable: {args.out / 'table.md'}\n"
                  f"storyboard: {args.out / 'storyboard.png'}")
    return 0  # the episode ran; whether it succeeded is the result above, not an error


def save_storyboard(frames: list[tuple[str, object]], path: Path, title: str) -> Path:
    """One row of agent-view images, each under its caption (the subtask that starts there, or the end)."""
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(frames), figsize=(2.2 * len(frames), 2.9), squeeze=False)
    for ax, (caption, image) in zip(axes[0], frames, strict=True):
        ax.imshow(image)
        ax.set_axis_off()
        ax.set_title("\n".join(textwrap.wrap(caption.replace("subtask ", ""), 30)), fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.92))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
