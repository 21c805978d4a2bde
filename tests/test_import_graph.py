"""Imports go one way: a module imports only its own layer or lower ones (docs/architecture.md).

    logic <- tasks <- sim <- data <- models <- training <- runtime <- evaluation <- cli

The base modules (hwm, hwm.errors, hwm.seeds, hwm.parallel, hwm.configs, hwm.fileio, hwm.provenance) may be
imported from any layer and import only each other. Every import counts: at the top of a module, inside a function, or a
constant ``importlib.import_module("hwm....")``.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "hwm"
LAYERS = ("logic", "tasks", "sim", "data", "models", "training", "runtime", "evaluation", "cli")
BASE = ("hwm", "hwm.errors", "hwm.seeds", "hwm.parallel", "hwm.configs", "hwm.fileio", "hwm.provenance")


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def rank(module: str) -> int | None:
    """-1 for a base module, the layer's index for a module inside a layer, None outside hwm."""
    if module in BASE:
        return -1
    parts = module.split(".")
    if parts[0] != "hwm" or len(parts) < 2:
        return None
    if parts[1] in LAYERS:
        return LAYERS.index(parts[1])
    raise AssertionError(f"{module}: neither a base module nor in a layer {LAYERS}: add it to one")


def _is_module(name: str) -> bool:
    rel = Path(*name.split("."))
    return (ROOT / rel).with_suffix(".py").exists() or (ROOT / rel / "__init__.py").exists()


def imported(path: Path) -> list[tuple[int, str]]:
    """(line, module) for every hwm module the file imports."""
    me = module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                src = ".".join([*base, node.module] if node.module else base)
            else:
                src = node.module or ""
            # `from hwm.sim import env` imports the module hwm.sim.env (and, first, hwm.sim)
            subs = [f"{src}.{a.name}" for a in node.names if _is_module(f"{src}.{a.name}")]
            out += [(node.lineno, m) for m in (subs or [src])]
            if subs:
                out.append((node.lineno, src))
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute | ast.Name)
              and getattr(node.func, "attr", getattr(node.func, "id", None)) == "import_module"
              and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            out.append((node.lineno, node.args[0].value))
    return [(line, m) for line, m in out if m == "hwm" or m.startswith("hwm.")]


def offending_edges() -> list[str]:
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        me = module_name(path)
        mine = rank(me)
        for line, target in imported(path):
            theirs = rank(target)
            if theirs is None or theirs <= mine or target == me:
                continue
            where = "a base module" if mine == -1 else f"layer {LAYERS[mine]}"
            bad.append(f"{path.relative_to(ROOT)}:{line}: {me} ({where}) imports {target} "
                       f"(layer {LAYERS[theirs]})")
    return bad


def test_every_module_is_in_a_layer_or_base():
    for path in PACKAGE.rglob("*.py"):
        rank(module_name(path))


def test_imports_point_down_the_layers():
    bad = offending_edges()
    assert not bad, f"{len(bad)} import(s) against the layer order {' <- '.join(LAYERS)}:\n" + "\n".join(bad)


if __name__ == "__main__":
    print("\n".join(offending_edges()))
