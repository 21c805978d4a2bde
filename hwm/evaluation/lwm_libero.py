"""Which LIBERO tasks a trained logical world model plans, and which of their words its vocabulary lacks.

Symbolic only (no LIBERO install needed)::

    python -m hwm.evaluation.lwm_libero --model checkpoints/tiny/lwm

One search per task (the default beam search with the judge, seed 0); a plan counts when the symbolic layer
accepts it as reaching the goal. The shipped tiny model was trained on the built-in task suite's names only, so a
task whose objects or actions it never saw (LIBERO's moka pots, mugs, stove) is expected to fail: the table says
which words are out of its vocabulary.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from hwm.sim.libero.suite import list_libero_tasks, load_libero_task


def out_of_vocabulary(tokenizer, words: list[str]) -> list[str]:
    """The words the tokenizer can only write with its unknown token."""
    unk = tokenizer.unk_token_id
    return [w for w in words if unk in tokenizer(w)["input_ids"]]


def main(argv: list[str] | None = None) -> int:
    import torch

    from hwm.logic.validate import check_plan
    from hwm.models.lwm.modeling_lwm import LogicalWorldModel
    from hwm.models.lwm.search_lwm import SearchConfig, plan_with_lwm
    from hwm.models.lwm.tokenizer_lwm import load_tokenizer

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", type=Path, default=Path("checkpoints/tiny/lwm"), help="a logical world model folder")
    p.add_argument("--tasks", default=None, help="a LIBERO suite (libero-10, libero-loho); default: every LIBERO task")
    p.add_argument("--only", default=None, help="comma-separated task names (of --tasks) to run")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    model = LogicalWorldModel.load(args.model)
    tokenizer = load_tokenizer(args.model)
    print("| task | plan | steps / optimal | seconds | words out of the model's vocabulary |")
    print("|---|---|---|---|---|")
    planned = 0
    names = list_libero_tasks(args.tasks)
    if not names:
        p.error(f"--tasks: no LIBERO suite {args.tasks!r}; the suites are "
                f"{', '.join(sorted({n.partition('/')[0] for n in list_libero_tasks()}))}")
    if args.only:
        wanted = [n.strip() for n in args.only.split(",") if n.strip()]
        unknown = [n for n in wanted if n not in names]
        if unknown:
            p.error(f"--only: {unknown[0]!r} is not a LIBERO task{' of ' + args.tasks if args.tasks else ''}")
        names = [n for n in names if n in wanted]
    for name in names:
        spec = load_libero_task(name).spec
        problem = spec.problem()
        words = sorted(spec.objects) + [f"({a}" for a in sorted(problem.domain.actions)]
        result = plan_with_lwm(model, problem, cfg=SearchConfig(seed=0))
        ok = check_plan(problem, result.actions).ok
        planned += ok
        missing = ", ".join(w.lstrip("(") for w in out_of_vocabulary(tokenizer, words)) or "-"
        print(f"| {name} | {'valid' if ok else 'none'} | {len(result.actions)} / {spec.plan_length} | "
              f"{result.seconds:.2f} | {missing} |", flush=True)
    print(f"\n{planned} of {len(names)} tasks planned")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
