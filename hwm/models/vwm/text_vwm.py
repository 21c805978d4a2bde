"""A fixed symbol vocabulary for the canonical text of actions and states (shared by vwm and state estimation).

Canonical text ``(put-in butter_1 drawer_1)`` becomes ``( put-in butter_1 drawer_1 )``: one token per
parenthesis, predicate/action name and object name. The vocabulary is the domain's names plus every object
of the built-in task suite, so it needs no training and never changes between models; an unknown word maps
to ``[UNK]`` (and is counted), never to a crash.
"""

from __future__ import annotations

import re
from functools import lru_cache

SPECIALS = ("[PAD]", "[UNK]", "[ACT]", "[STATE]", "(", ")")
WORD = re.compile(r"\(|\)|[^\s()]+")
"""One token of canonical text: a parenthesis or a name."""


@lru_cache(maxsize=1)
def symbol_vocabulary() -> tuple[str, ...]:
    from hwm.logic.pddl_io import builtin_domain
    from hwm.tasks import list_tasks, load_task

    domain = builtin_domain()
    words = set(domain.predicates) | set(domain.actions) | {"none"}
    for name in list_tasks():
        words |= set(load_task(name).objects)
    for i in range(1, 5):  # a few more instance numbers than the suite uses
        words |= {f"{base}_{i}" for base in {w.rsplit("_", 1)[0] for w in words if w[-1].isdigit()}}
    return SPECIALS + tuple(sorted(words))


class SymbolTokenizer:
    def __init__(self) -> None:
        self.vocab = symbol_vocabulary()
        self.ids = {w: i for i, w in enumerate(self.vocab)}
        self.pad_id, self.unk_id = self.ids["[PAD]"], self.ids["[UNK]"]

    def __len__(self) -> int:
        return len(self.vocab)

    def encode(self, action: str, state: str, max_len: int) -> list[int]:
        """``[ACT] ( pick butter_1 table ) [STATE] ( on ... ) ...`` truncated to max_len."""
        words = ["[ACT]", *WORD.findall(action), "[STATE]", *WORD.findall(state)]
        return [self.ids.get(w, self.unk_id) for w in words][:max_len]
