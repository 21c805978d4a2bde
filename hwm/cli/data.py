"""``hwm data ...``: datasets and traces."""

from __future__ import annotations

import argparse
from pathlib import Path

from hwm import seeds
from hwm.cli import args as types
from hwm.cli.args import default_threads, workers_help


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("data", help="generate, annotate and inspect datasets and CoT traces",
                       description="Datasets for training the H-WM components.")
    dsub = p.add_subparsers(dest="data_command", metavar="DATA_COMMAND", required=True)
    t = dsub.add_parser(
        "traces", help="chain-of-thought traces for the logical world model",
        description="Write search/judge/plan trace records (JSON lines) from random problems and "
        "the short task suite. See hwm/data/traces.py for the format. Resumable.",
    )
    t.add_argument("--out", type=types.output_dir, default=Path("runs/traces/train"))
    t.add_argument("--problems", type=types.non_negative_int, default=2000,
                   help="number of random problems (0: only the short and --tasks ones)")
    t.add_argument("--split", choices=("train", "valid", "eval"), default="train",
                   help="seed range to draw problems from (held-out sets: valid, eval)")
    t.add_argument("--min-steps", type=types.plan_steps, default=1, help="shortest plan, 1-20 (default 1)")
    t.add_argument("--max-steps", type=types.plan_steps, default=20, help="longest plan, 1-20 (default 20)")
    t.add_check(types.ordered("--min-steps", "--max-steps"))
    t.add_argument("--negatives", type=types.non_negative_int, default=3,
                   help="judge negatives per plan step (the first is always a near miss that is not applicable)")
    t.add_argument("--no-short-tasks", action="store_true", help="leave out the short task suite")
    t.add_argument("--tasks", default=None, metavar="TASKS",
                   help="also the reference plans of these tasks: suites or comma-separated names of either "
                   "simulator (e.g. libero-loho, libero-10: LIBERO's object names enter the vocabulary; no LIBERO "
                   "install needed)")
    t.add_argument("--state-dropout", type=types.fraction, default=0.0,
                   help="fraction of search records whose prompt state misses 10-40%% of its atoms")
    t.add_argument("--detours", type=types.fraction, default=0.0,
                   help="probability per plan step of also writing records from an off-plan state (one random "
                   "other action away), labelled with an optimal step from there: teaches recovery in search")
    t.add_argument("--workers", type=types.positive_int, default=default_threads(), help=workers_help())
    t.set_defaults(func=cmd_traces)

    g = dsub.add_parser(
        "generate", help="record expert demonstrations into a LeRobot v3 dataset",
        description="Run the scripted expert over tasks x seeds (parallel workers, resumable) and write a "
        "logically synchronized dataset: two camera videos, q, actions, logical state/action, subtask index, "
        "keyframes and completion labels per frame. With --backend libero the episodes run in LIBERO's scenes "
        "and the dataset uses the feature names of the community's LIBERO datasets (docs/libero.md).",
    )
    types.add_backend_argument(g, "to record in")
    g.add_argument("--out", type=types.output_dir, default=Path("runs/data/short"))
    g.add_argument("--tasks", default=None,
                   help="a suite (short, loho; libero-loho with --backend libero) or comma-separated task names "
                   "(default: short; libero-loho with --backend libero)")
    g.add_argument("--episodes", type=types.positive_int, default=200)
    g.add_argument("--split", choices=("train", "valid", "eval"), default="train", help="layout seed range")
    g.add_argument("--image-size", type=types.image_size, default=None,
                   help="camera size in px (default: 128; 256 with --backend libero, as LIBERO's datasets)")
    g.add_argument("--max-steps", type=types.positive_int, default=None,
                   help="end an episode after this many control steps (default: the env's limit, 300 per plan step)")
    g.add_argument("--imperfect", type=types.fraction, default=None,
                   help="fraction of episodes with a deliberate missed grasp and a retry (default: 0.1; the LIBERO "
                   "expert makes none: 0)")
    g.add_argument("--aim-error", type=types.fraction, default=0.0,
                   help="per pick/take-out, the probability that the expert first comes down beside "
                   "the object (--aim-offset) and then corrects sideways above it (frames of the mistake: "
                   "logic.injected)")
    g.add_argument("--aim-offset", type=types.non_negative_float, nargs=2, default=(0.015, 0.045),
                   metavar=("MIN", "MAX"),
                   help="with --aim-error: how far beside the object (m, uniform in [MIN, MAX], random direction)")
    g.add_argument("--aim-height", type=types.fraction, nargs=2, default=(0.0, 0.0), metavar=("MIN", "MAX"),
                   help="with --aim-error: where the off-target descent stops, uniform in [MIN, MAX] of the way "
                   "from just above the object's top (0) up to the transfer height (1); default 0 0 (low)")
    g.add_check(types.ordered_pair("--aim-offset"))
    g.add_check(types.ordered_pair("--aim-height"))
    g.add_argument("--seed-offset", type=types.non_negative_int, default=0,
                   help="first layout seed = the split's first seed + this (more data without repeating a "
                   "dataset's layouts: e.g. 200 after a 200-episode set)")
    g.add_argument("--plan-order", choices=("reference", "random", "random-goal"), default="reference",
                   help="reference: the expert follows each task's reference plan; random: a shortest plan "
                   "drawn per episode (every order a planner may choose, e.g. the bowl on the cabinet "
                   "first or last); random-goal: a random goal in the task's scene per episode (2-10 steps; never "
                   "a goal the benchmark scores, never through the end state of a loho-long plan) and a random "
                   "shortest plan to it")
    g.add_argument("--place-spot", choices=("best", "random", "random-surface"), default="best",
                   help="where a place / put-in off the table puts its object: best (the expert's rule: the "
                   "clearest spot farthest from the region's centre, so the first object on a tray always "
                   "goes to the same corner), random (any spot as clear as the best, drawn per step: only "
                   "the subgoal image tells where, which H-WM's goal expert is given) or random-surface (random "
                   "on surfaces such as the tray, the rule in containers such as the basket and the drawer)")
    g.add_argument("--workers", type=types.positive_int, default=default_threads(), help=workers_help())
    g.add_argument("--force-new", action="store_true",
                   help="start afresh in --out even if it holds a dataset made with other settings (refused "
                   "otherwise, see OUT/run.json): the old dataset (meta, data, videos, staging, features, "
                   "job.json, run.json) is moved to OUT/replaced-TIME/, not deleted")
    g.add_check(_seeds_in_split)
    g.set_defaults(func=cmd_generate)

    r = dsub.add_parser(
        "recover", help="DAgger-style recovery demonstrations for the grasp steps",
        description="Run a trained guided policy (logic-guided, or H-WM with the true f_goal) on pick/take-out "
        "steps from TRAIN-seed layouts; where it "
        "closes on nothing, runs out of steps, or (rewound) mid-approach, the scripted expert takes over and only "
        "the expert's part is recorded, in the same format as `hwm data generate`. With --cases on place/put-in "
        "steps, a release where the effect does not hold is rewound to shortly before it, the object still held. "
        "Train on it together with the "
        "demonstrations: `hwm train vla --data DEMOS RECOVERY`. Resumable.",
    )
    r.add_argument("--policy", type=types.input_dir, required=True,
                   help="guided policy folder (RUN/model): logic-guided, or H-WM, run with f_goal = phi of the "
                   "expert's result of the step (as `hwm eval vla` runs it)")
    r.add_argument("--encoder", type=types.input_dir, default=None,
                   help="frozen phi folder for an H-WM policy (default: the encoder_path in its config)")
    r.add_argument("--out", type=types.output_dir, default=Path("runs/data/recovery"))
    r.add_argument("--episodes", type=types.positive_int, default=400)
    r.add_argument("--seed-offset", type=types.non_negative_int, default=500_000,
                   help="first TRAIN seed (offset into the range), away from `hwm data generate`'s layouts")
    r.add_argument("--policy-steps", type=types.positive_int, default=160,
                   help="control steps before the expert takes over")
    r.add_argument("--policy-prefix", action="store_true",
                   help="the policy also runs the step before the grasp, as the runtime does (the head must fire "
                   "10 steps in a row), on the LoHo grasps that follow a put-in/place/close; the expert's prefix "
                   "is the fallback when that step fails")
    r.add_argument("--cases", nargs="+", default=None, metavar="TASK:STEP",
                   help="the steps to run instead of the built-in grasp cases, as task:plan-step-index of the "
                   "task's reference plan (e.g. loho/t1:4 = its close-drawer); cases rotate over the episodes")
    r.add_argument("--workers", type=types.positive_int, default=default_threads(), help=workers_help())
    r.add_argument("--force-new", action="store_true",
                   help="start afresh in --out even if it holds a dataset made with other settings (refused "
                   "otherwise, see OUT/run.json): the old dataset (meta, data, videos, staging, features, "
                   "job.json, run.json) is moved to OUT/replaced-TIME/, not deleted")
    r.add_check(_seeds_in_split)
    r.set_defaults(func=cmd_recover)

    a = dsub.add_parser(
        "annotate", help="replay episodes and re-derive logical labels",
        description="Replay each episode's actions from its layout seed, in the simulator it was recorded in "
        "(built-in, or LIBERO's scenes: the episode's metadata says), and re-derive the logical state with the "
        "predicate classifiers; report frames where recorded and re-derived labels disagree.",
    )
    a.add_argument("root", type=types.input_dir, help="dataset folder")
    a.add_argument("--episodes", type=types.episode_list, default=None, help="e.g. 0-9 or 3,5,8 (default: all)")
    a.set_defaults(func=cmd_annotate)

    i = dsub.add_parser("inspect", help="summarize a dataset and draw a keyframe contact sheet",
                        description="Print episodes, frames, tasks, success rate and label disagreements; "
                        "write a PNG contact sheet of one episode's keyframes.")
    i.add_argument("root", type=types.input_dir, help="dataset folder")
    i.add_argument("--episode", type=types.non_negative_int, default=0, help="episode of the contact sheet (default 0)")
    i.add_argument("--png", type=types.output_file, default=None, help="default: ROOT/contact_sheet_EPISODE.png")
    i.set_defaults(func=cmd_inspect)

    u = dsub.add_parser("upgrade", help="rewrite a dataset's metadata in the LeRobot v3 layout (idempotent)",
                        description="Rewrite meta/info.json, meta/tasks.parquet, meta/stats.json and the episodes "
                        "table of a dataset written before hwm 0.2 as LeRobot v3 writes them (statistics of every "
                        "feature from the data files and from frames sampled out of the videos). Frames and "
                        "videos are not touched; running it again changes nothing.")
    u.add_argument("root", type=types.input_dir, help="dataset folder")
    u.add_argument("--check", action="store_true", help="only list what deviates; exit 1 if anything does")
    u.set_defaults(func=cmd_upgrade)

    from hwm.cli.encoder import register_cache

    register_cache(dsub)  # hwm data cache-features (frozen-encoder features, see hwm/models/encoder)


def cmd_traces(args: argparse.Namespace) -> int:
    from hwm.data.trace_gen import TraceJob, generate_traces
    from hwm.sim.backends import task_names

    job = TraceJob(
        out=str(args.out), seed_start=seeds.RANGES[args.split].start, n_problems=args.problems,
        min_steps=args.min_steps, max_steps=args.max_steps, negatives_per_step=args.negatives,
        include_short_tasks=not args.no_short_tasks and args.split == "train", state_dropout=args.state_dropout,
        detours=args.detours, tasks=tuple(task_names(args.tasks)) if args.tasks else (),
    )
    info = generate_traces(job, workers=args.workers)
    print(f"wrote {info['records']} records in {len(info['files'])} files to {args.out}")
    return 0


def _episode_list(text: str | None) -> list[int] | None:
    return types.parse_episode_list(text)


def _seeds_in_split(args: argparse.Namespace) -> str | None:
    """The first layout seed (the split's first + --seed-offset) must stay inside the split's range."""
    split = getattr(args, "split", "train")
    r = seeds.RANGES[split]
    if r.start + args.seed_offset not in r:
        return (f"--seed-offset {args.seed_offset}: the first seed {r.start + args.seed_offset} is outside the "
                f"{split} range [{r.start}, {r.stop}); give at most {len(r) - 1}")
    return None


DEFAULTS = {"builtin": {"tasks": "short", "imperfect": 0.1}, "libero": {"tasks": "libero-loho", "imperfect": 0.0}}


def cmd_generate(args: argparse.Namespace) -> int:
    from hwm.data.generate import GenerateJob, generate
    from hwm.sim.backends import get_backend

    sim = get_backend(args.backend)
    sim.require()  # a missing extra: one line with the install command, before any worker starts
    default = DEFAULTS[args.backend]
    job = GenerateJob(out=str(args.out), tasks=sim.task_names(args.tasks or default["tasks"]), episodes=args.episodes,
                      seed_start=seeds.check_range(seeds.RANGES[args.split].start + args.seed_offset,
                                                   args.split),
                      image_size=args.image_size or sim.default_image_size,
                      imperfect=default["imperfect"] if args.imperfect is None else args.imperfect,
                      aim_error=args.aim_error, aim_offset=tuple(args.aim_offset),
                      aim_height=tuple(args.aim_height), plan_order=args.plan_order,
                      place_spot=args.place_spot, backend=args.backend, max_steps=args.max_steps)
    info = generate(job, workers=args.workers, force_new=args.force_new)
    gen = info["generation"]
    print(f"{info['total_episodes']} episodes, {info['total_frames']} frames in {args.out}; this run: "
          f"{gen['episodes_this_run']} episodes in {gen['seconds_this_run']:.0f} s "
          f"({gen['successes_this_run']} successful)")
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    from hwm.data.recovery import AFTER_STEP_CASES, RecoveryJob, generate_recovery, parse_cases, takeover_counts
    from hwm.runtime.controller import COMPLETION_STEPS

    job = RecoveryJob(out=str(args.out), policy=str(args.policy), episodes=args.episodes,
                      seed_start=seeds.check_range(seeds.TRAIN.start + args.seed_offset, "train"),
                      policy_steps=args.policy_steps, policy_prefix=args.policy_prefix,
                      encoder=str(args.encoder) if args.encoder else None,
                      policy_loader="hwm.models.vla.policy_vla:load_for_recovery", completion_steps=COMPLETION_STEPS)
    if args.cases:
        job.cases = [list(c) for c in parse_cases(args.cases)]
    elif args.policy_prefix:
        job.cases = [list(c) for c in AFTER_STEP_CASES]
    info = generate_recovery(job, workers=args.workers, force_new=args.force_new)
    gen = info["generation"]
    kinds = ", ".join(f"{k} {n}" for k, n in sorted(takeover_counts(str(args.out)).items()))
    print(f"{info['total_episodes']} recovery episodes, {info['total_frames']} frames in {args.out} "
          f"(takeovers: {kinds}); this run: {gen['episodes_this_run']} episodes in {gen['seconds_this_run']:.0f} s")
    return 0


def cmd_annotate(args: argparse.Namespace) -> int:
    from hwm.data.generate import annotate

    selection = _episode_list(args.episodes)
    report = annotate(args.root, selection)
    agreement = report["agreement"]
    replayed = f"replayed {len(selection)} episodes; " if selection is not None else ""
    # The report merges per episode: its totals cover every episode annotated so far, not only this selection.
    print(f"{replayed}the report covers {report['episodes']} episodes, {report['frames']} frames; recorded labels "
          f"reproduced on {100 * agreement:.2f}% of frames" if agreement is not None
          else f"{replayed}no recorded labels to compare")
    for d in report["disagreements"][:10]:
        print(f"  episode {d['episode']} frame {d['frame']}:")
        print(f"    recorded {d['recorded']}\n    derived  {d['derived']}")
    print(f"report: {args.root}/meta/annotation_report.json")
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    from hwm.data.inspect import inspect_dataset

    print(inspect_dataset(args.root, args.episode, args.png))
    return 0


def cmd_upgrade(args: argparse.Namespace) -> int:
    from hwm.data.upgrade import check_layout, upgrade

    if args.check:
        deviations = check_layout(args.root)
        for d in deviations:
            print(f"  - {d}")
        print(f"{args.root}: " + (f"{len(deviations)} deviations from the LeRobot v3 layout" if deviations
                                  else "metadata in the LeRobot v3 layout"))
        return 1 if deviations else 0
    before, info = upgrade(args.root)
    if before:
        print(f"{args.root}: rewrote the metadata ({info['total_episodes']} episodes, {info['total_frames']} "
              f"frames); fixed {len(before)} deviations:")
        for d in before:
            print(f"  - {d}")
    else:
        print(f"{args.root}: already in the LeRobot v3 layout (metadata rewritten, unchanged)")
    return 0
