"""Grounded reasons: decode a proposal's ``because`` field so that every positive reason is a fact of its state.

Why: the tiny model reads the goal, ``<missing>`` and state lines in one vocabulary and often writes a goal
atom as a reason (``because: (in bbq_sauce_3 drawer_1)`` while the sauce is on the table); the search then
rejects the proposal as inconsistent with its own state (measured: 12 of 16 samples at the start of one
random problem). Decoding the reasons from the state's atoms turns those samples into proposals whose
action follows from true reasons. It knows the state only, nothing of the action schemas (that is the
verifier). Negated reasons (``(not (closed drawer_1))``) are left free; the search still checks them.

One token-level trie per prompt, over the state's atoms as the tokenizer splits them in the text, plus
two more paths: ``(not`` (free until its parentheses close) and ``|`` (the field is over). Works with
any tokenizer whose pieces split at the spaces between atoms (ours; byte-level BPE with leading spaces).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

_ATOM, _NOT, _END = "atom", "not", "end"


@dataclass
class _Node:
    children: dict[int, _Node] = field(default_factory=dict)
    mark: str | None = None  # what a path ending here was: an atom, the "(not" opener or the "|" closer


@dataclass
class _Row:
    phase: int = 0  # 0: before "because:", 1: in the reasons, 2: after them (free)
    node: _Node | None = None  # position in the trie while in a reason (None: between reasons)
    depth: int = 0  # open parentheses inside a free "(not ...)" reason (0: not in one)
    tail: list[int] = field(default_factory=list)  # last tokens, to spot "because:"


class ReasonConstraint:
    """Per-row allowed next tokens for ``B`` decoding rows; ``atoms[owner[i]]`` are row i's state atoms."""

    def __init__(self, tokenizer, atoms: list[list[str]], owners: list[int], vocab_size: int) -> None:
        self.vocab_size = vocab_size
        self.opener = self._ids(tokenizer, " because:")
        self.tries = [self._trie(tokenizer, a) for a in atoms]
        self.rows = [_Row() for _ in owners]
        self.owners = owners
        pieces = tokenizer.convert_ids_to_tokens(list(range(vocab_size)))
        self.paren = [(p or "").count("(") - (p or "").count(")") for p in pieces]

    @staticmethod
    def _ids(tokenizer, text: str) -> list[int]:
        return tokenizer(text, add_special_tokens=False)["input_ids"]

    def _trie(self, tokenizer, atoms: list[str]) -> _Node:
        root = _Node()
        for text, mark in [*((a, _ATOM) for a in atoms), ("(not", _NOT), ("|", _END)]:
            node = root
            for t in self._ids(tokenizer, " " + text):
                node = node.children.setdefault(t, _Node())
            node.mark = node.mark or mark
        return root

    def advance(self, tokens: list[int]) -> None:
        """Feed the token each row just produced."""
        for i, t in enumerate(tokens):
            self._advance(self.rows[i], self.tries[self.owners[i]], t)

    def prefix_allowed(self, row: int, tokens: list[int]) -> list[int]:
        """Stateless form for ``transformers``' ``prefix_allowed_tokens_fn``: replay a row's new tokens."""
        state, trie = _Row(), self.tries[self.owners[row]]
        for t in tokens:
            self._advance(state, trie, t)
        if state.phase != 1 or state.depth:
            return list(range(self.vocab_size))
        return list((state.node or trie).children)

    def _advance(self, row: _Row, trie: _Node, t: int) -> None:
        if row.phase == 0:
            row.tail = [*row.tail, t][-len(self.opener):]
            if row.tail == self.opener:
                row.phase = 1
        elif row.phase == 1:
            if row.depth:  # inside a free negated reason
                row.depth = max(0, row.depth + self.paren[t])
                return
            node = (row.node or trie).children.get(t)
            if node is None:  # cannot happen under the mask; stop constraining this row
                row.phase = 2
                return
            if node.mark is None:
                row.node = node  # a longer path goes on (an atom's pieces, or "(not" over "(")
                return
            row.node = None
            if node.mark == _NOT:
                row.depth = 1
            elif node.mark == _END:
                row.phase = 2

    def allowed(self) -> torch.Tensor | None:
        """(B, V) bool: tokens each row may produce next; None when no row is constrained."""
        mask = None
        for i, row in enumerate(self.rows):
            if row.phase != 1 or row.depth:
                continue
            node = row.node or self.tries[self.owners[i]]
            if mask is None:
                mask = torch.ones(len(self.rows), self.vocab_size, dtype=torch.bool)
            mask[i] = False
            mask[i, list(node.children)] = True
        return mask
