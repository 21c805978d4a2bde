"""A fixed symbol vocabulary for the canonical text of actions and states (shared by vwm and state estimation).

Canonical text ``(put-in butter_1 drawer_1)`` becomes ``( put-in butter_1 drawer_1 )``: one token per
parenthesis, predicate/action name and object name. The vocabulary is the domain's names plus every object
of the built-in task suite, so it needs no training and never changes between models; an unknown word maps
to ``[UNK]`` (and is counted), never to a crash. A model for LIBERO's scenes names the ``libero`` set instead
(its config's ``symbols``): the same words plus those of LIBERO's tasks and of the libero domain.
"""

from __future__ import annotations

import re
from functools import lru_cache

SPECIALS = ("[PAD]", "[UNK]", "[ACT]", "[STATE]", "(", ")")
WORD = re.compile(r"\(|\)|[^\s()]+")
"""One token of canonical text: a parenthesis or a name."""


SYMBOL_SETS = ("builtin", "libero")


def check_symbols(symbols: str) -> None:
    """One line naming the choices, for a config's ``symbols``."""
    from hwm.errors import HwmError

    if symbols not in SYMBOL_SETS:
        raise HwmError(f"symbols must be one of {', '.join(SYMBOL_SETS)}, got {symbols!r}")


@lru_cache(maxsize=2)
def symbol_vocabulary(symbols: str = "builtin") -> tuple[str, ...]:
    from hwm.logic.pddl_io import builtin_domain
    from hwm.tasks import list_tasks, load_task

    check_symbols(symbols)
    domain = builtin_domain()
    words = set(domain.predicates) | set(domain.actions) | {"none"}
    for name in list_tasks():
        words |= set(load_task(name).objects)
    if symbols == "libero":  # LIBERO's task files and the libero domain (no LIBERO install needed)
        from hwm.sim.backends import get_backend

        libero, lib_domain = get_backend("libero"), builtin_domain("libero")
        words |= set(lib_domain.predicates) | set(lib_domain.actions)
        for name in libero.list_tasks():
            words |= set(libero.load_task(name).objects)
    for i in range(1, 5):  # a few more instance numbers than the suite uses
        words |= {f"{base}_{i}" for base in {w.rsplit("_", 1)[0] for w in words if w[-1].isdigit()}}
    return SPECIALS + tuple(sorted(words))


class SymbolTokenizer:
    def __init__(self, symbols: str = "builtin") -> None:
        self.vocab = symbol_vocabulary(symbols)
        self.ids = {w: i for i, w in enumerate(self.vocab)}
        self.pad_id, self.unk_id = self.ids["[PAD]"], self.ids["[UNK]"]

    def __len__(self) -> int:
        return len(self.vocab)

    def encode(self, action: str, state: str, max_len: int) -> list[int]:
        """``[ACT] ( pick butter_1 table ) [STATE] ( on ... ) ...`` truncated to max_len."""
        words = ["[ACT]", *WORD.findall(action), "[STATE]", *WORD.findall(state)]
        return [self.ids.get(w, self.unk_id) for w in words][:max_len]
