"""``hwm config show [MODEL]``: every setting of a model, with its type, preset value and one-line doc.

The same rows as a Markdown table (``--markdown``) make the configuration reference docs/config.md.
``--set KEY=VALUE`` of ``hwm train MODEL`` / ``hwm eval MODEL`` takes any of the fields listed here.
"""

from __future__ import annotations

import argparse
from typing import Any

from hwm.errors import HwmError

EXAMPLE = """examples:
  hwm config show                           # the models and their presets
  hwm config show vla                       # model / training / inference settings of the tiny preset
  hwm config show vla --preset paper
  hwm config show lwm --markdown            # the same as Markdown tables
  hwm config reference > docs/config.md     # the configuration reference of every model
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("config", help="show the settings of a model (fields, types, preset values, docs)",
                       description="Inspect the configuration of the trainable models.")
    csub = p.add_subparsers(dest="config_command", metavar="CONFIG_COMMAND", required=True)
    s = csub.add_parser(
        "show", help="every field of a model's configuration, per part (model / training / inference)",
        description="Print, per part of MODEL's configuration (model, training and, where it has run-time "
                    "options, inference), each field with its type, the preset's value and its one-line doc. "
                    "Without MODEL: list the models and their presets. Any field can be overridden with "
                    "`--set KEY=VALUE` on `hwm train MODEL` / `hwm eval MODEL`.",
        epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("model", nargs="?", default=None, metavar="MODEL", help="a model (omit to list them)")
    s.add_argument("--preset", default=None, help="preset to show (default: tiny, or the model's first)")
    s.add_argument("--markdown", action="store_true", help="print Markdown tables instead of rich tables")
    s.set_defaults(func=cmd_show)
    r = csub.add_parser("reference", help="the configuration reference of every model as Markdown (docs/config.md)",
                        description="Print docs/config.md: every model's parts and fields at its default preset.")
    r.set_defaults(func=cmd_reference)


def preset_names(module: Any) -> tuple[str, ...]:
    return tuple(getattr(module, "PRESET_NAMES", ()))


def default_preset(module: Any) -> str:
    names = preset_names(module)
    return "tiny" if "tiny" in names or not names else names[0]


def parts_of(model: str, preset: str | None = None) -> tuple[str, dict[str, Any]]:
    """(preset, {part: config instance}) of ``model``, through hwm.models.registry."""
    from hwm.models.registry import config_module

    module = config_module(model)
    preset = preset or default_preset(module)
    names = preset_names(module)
    if names and preset not in names:
        raise HwmError(f"{model} has no preset {preset!r}; choose from {', '.join(names)}")
    return preset, module.config_parts(preset)


def _md(cell: str) -> str:
    return cell.replace("|", "\\|").replace("\n", " ")


def markdown(model: str, preset: str, parts: dict[str, Any]) -> str:
    from hwm.configs import describe

    out = []
    for part, cfg in parts.items():
        out += [f"### {model}: {part} (`{type(cfg).__name__}`, preset `{preset}`)", "",
                f"| field | type | {preset} | description |", "|---|---|---|---|"]
        out += [f"| `{name}` | `{_md(tp)}` | `{_md(value)}` | {_md(doc)} |"
                for name, tp, value, doc in describe(cfg)]
        out.append("")
    return "\n".join(out)


def _list_models(markdown_out: bool) -> int:
    from hwm.models.registry import CONFIG_MODULES, config_module

    rows = [(name, ", ".join(preset_names(config_module(name))) or "-", path) for name, path in CONFIG_MODULES.items()]
    if markdown_out:
        print("| model | presets | configuration |\n|---|---|---|")
        for r in rows:
            print(f"| `{r[0]}` | {r[1]} | `{r[2]}` |")
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title="models (hwm config show MODEL)")
    for col in ("model", "presets", "configuration"):
        table.add_column(col)
    for r in rows:
        table.add_row(*r)
    Console().print(table)
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    if args.model is None:
        return _list_models(args.markdown)
    preset, parts = parts_of(args.model, args.preset)
    if args.markdown:
        print(markdown(args.model, preset, parts))
        return 0
    from rich.console import Console
    from rich.table import Table

    from hwm.configs import describe

    console = Console()
    for part, cfg in parts.items():
        table = Table(title=f"{args.model} {part} ({type(cfg).__name__}, preset {preset})", title_justify="left",
                      show_lines=False)
        table.add_column("field", style="bold", no_wrap=True)
        table.add_column("type", style="cyan")
        table.add_column(preset, style="green")
        table.add_column("description")
        for row in describe(cfg):
            table.add_row(*row)
        console.print(table)
    return 0


REFERENCE_HEADER = """# Configuration reference

Generated by `hwm config reference > docs/config.md` (a test keeps it current). Every trainable model has a
**model** config (what rebuilding the network needs), a **training** config (schedule, losses, data sampling)
and, where it has run-time options, an **inference** config; values computed from the data when training
starts (vocabularies, feature sizes, camera geometry) are stored in the checkpoint's `derived` section, not
here. The tables show each model's `tiny` preset (the CPU default); `hwm config show MODEL --preset paper`
shows the paper-scale values. Override any field with `--set KEY=VALUE` on `hwm train MODEL` (any part) or
`hwm eval MODEL` (inference fields); a value of the wrong type, a NaN or a value outside the field's range
(given at the end of its description) is refused, naming the field.
"""


def reference() -> str:
    """docs/config.md: the header, then every model's parts at its default preset."""
    from hwm.models.registry import CONFIG_MODULES

    out = [REFERENCE_HEADER]
    for model in CONFIG_MODULES:
        preset, parts = parts_of(model)
        out += [f"## {model}", "", markdown(model, preset, parts).rstrip("\n"), ""]
    return "\n".join(out)


def cmd_reference(args: argparse.Namespace) -> int:
    print(reference(), end="")
    return 0
