"""The tiny logical world model's tokenizer: a WordPiece vocabulary trained on our traces.

Canonical text splits into a head and continuation pieces, so object indices and closing
parentheses are shared across names: ``(on butter_1 table)`` → ``(on`` ``butter`` ``##_1``
``table`` ``##)``. Decoding is exact for canonical text (tested). Saved in Hugging Face format
(``tokenizer.json`` + ``PreTrainedTokenizerFast`` files).
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Iterable
from pathlib import Path

from tokenizers import Tokenizer, decoders, models, pre_tokenizers
from transformers import PreTrainedTokenizerFast

SPECIAL = {"pad_token": "[PAD]", "eos_token": "[EOS]", "bos_token": "[BOS]", "unk_token": "[UNK]"}
# head: "(pred", a name without its index suffix, a number, or any other run; then suffix pieces.
_HEAD = re.compile(r"\(?[a-z][a-z_-]*[a-z]|\(?[a-z]|[0-9]+|<[a-z]+>|[^\s_)(.,:;|]+|[(|;:,.]")
_SUFFIX = re.compile(r"_[0-9]+|\)|[.,:;]")


def split_word(word: str) -> list[str]:
    """Split one whitespace-free word into WordPiece tokens (continuations prefixed ``##``)."""
    pieces: list[str] = []
    pos = 0
    while pos < len(word):
        first, second = (_SUFFIX, _HEAD) if pieces else (_HEAD, _SUFFIX)
        m = first.match(word, pos) or second.match(word, pos)
        if m is None or m.end() == pos:  # an unexpected character: keep it as its own piece
            piece = word[pos]
            pos += 1
        else:
            piece, pos = m.group(), m.end()
        pieces.append(piece if not pieces else "##" + piece)
    return pieces


def train_tokenizer(texts: Iterable[str], extra_words: Iterable[str] = ()) -> PreTrainedTokenizerFast:
    """Build the vocabulary from every piece seen in ``texts`` (and ``extra_words``)."""
    counts: Counter[str] = Counter()
    for text in list(texts) + list(extra_words):
        for word in text.split():
            counts.update(split_word(word))
    vocab = {tok: i for i, tok in enumerate(SPECIAL.values())}
    for tok, _ in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])):
        vocab.setdefault(tok, len(vocab))
    core = Tokenizer(models.WordPiece(vocab, unk_token=SPECIAL["unk_token"], max_input_chars_per_word=200))
    core.pre_tokenizer = pre_tokenizers.WhitespaceSplit()
    core.decoder = decoders.WordPiece(prefix="##", cleanup=False)
    tok = PreTrainedTokenizerFast(tokenizer_object=core, **SPECIAL)
    tok.padding_side = "right"
    return tok


def load_tokenizer(folder: str | Path) -> PreTrainedTokenizerFast:
    return PreTrainedTokenizerFast.from_pretrained(str(folder))


def object_vocabulary() -> list[str]:
    """Every name the generator and the task suite can produce, so none is out of vocabulary."""
    from hwm.tasks.generator import CONTAINER_CLASSES, DRAWER_CLASSES, MOVABLE_CLASSES, SURFACE_CLASSES

    names = ["table"]
    for cls in MOVABLE_CLASSES + SURFACE_CLASSES + CONTAINER_CLASSES + DRAWER_CLASSES:
        names += [f"{cls}_{i}" for i in range(1, 13)]
    return names
