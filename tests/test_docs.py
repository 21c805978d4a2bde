"""The commands the README and docs/ show are commands this hwm accepts (they parse; nothing runs)."""

import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

from hwm.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
PLACEHOLDERS = ("...", "MODEL", "DIR", "NAME", "COMMAND", "KEY=VALUE", "[")


def doc_commands() -> list[tuple[str, str]]:
    """(file, command) for every `hwm ...` line of a code block and every inline `hwm ... --option`."""
    out = []
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        text = path.read_text()
        lines = [line.split("#")[0].strip() for block in re.findall(r"```(?:bash)?\n(.*?)```", text, re.S)
                 for line in block.replace("\\\n", " ").splitlines()]
        lines += [c for c in re.findall(r"`(hwm [^`]+)`", text) if " --" in c]
        out += [(path.name, c.split(">")[0].strip()) for c in lines
                if c.startswith("hwm ") and not any(p in c for p in PLACEHOLDERS)]
    return out


@pytest.mark.parametrize(("doc", "command"), doc_commands())
def test_documented_commands_parse(doc, command):
    parser, err = build_parser(), io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            parser.parse_args(shlex.split(command)[1:])
    except SystemExit as exit_:
        assert exit_.code in (0, None), f"{doc}: `{command}`: {err.getvalue().strip()}"


def test_the_docs_show_commands_at_all():
    assert len(doc_commands()) > 30
