"""What the understanding expert reads for each variant, and a word-level tokenizer for it.

``unguided``: the task instruction; ``language``: the subtask as a sentence ("put the butter 1 in the
drawer 1"); ``logic`` / ``hwm``: the canonical logical action "(put-in butter_1 drawer_1)". The
vocabulary is stored in the config, so a saved policy reads exactly what it was trained on.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch

from hwm.data.traces import LIBERO_SENTENCE_TEMPLATES
from hwm.data.traces import SENTENCE_TEMPLATES as _SENTENCE
from hwm.errors import HwmError

PAD, UNK = "[pad]", "[unk]"


def parse_action_text(text: str) -> tuple[str, list[str]]:
    """'(put-in butter_1 drawer_1)' -> ('put-in', ['butter_1', 'drawer_1'])."""
    t = text.strip()
    if not (t.startswith("(") and t.endswith(")")) or len(t) < 3:
        raise HwmError(f"not a canonical action text: {text!r} (expected e.g. '(pick butter_1 table)')")
    name, *args = t[1:-1].split()
    return name, args


def action_sentence(text: str) -> str:
    name, args = parse_action_text(text)
    template = _SENTENCE.get(name) or LIBERO_SENTENCE_TEMPLATES.get(name)
    if template is None:
        raise HwmError(f"unknown action {name!r} in {text!r}; known: {sorted(_SENTENCE | LIBERO_SENTENCE_TEMPLATES)}")
    return template.format(*(a.replace("_", " ") for a in args))


def conditioning_text(variant: str, logic_action: str, instruction: str) -> str:
    """The text the policy is conditioned on, per variant."""
    if variant == "unguided":
        return instruction
    if variant == "language":
        return action_sentence(logic_action)
    return logic_action


def words(text: str) -> list[str]:
    return text.lower().replace("(", " ").replace(")", " ").replace(".", " ").replace(",", " ").split()


def build_vocab(texts: Iterable[str]) -> list[str]:
    vocab = sorted({w for t in texts for w in words(t)})
    for template in _SENTENCE.values():
        vocab.extend(w for w in words(template.replace("{0}", "").replace("{1}", "")) if w not in vocab)
    return [PAD, UNK, *sorted(set(vocab) - {PAD, UNK})]


def suite_texts() -> list[str]:
    """Instructions, object names and every ground action (canonical and as a sentence) of the built-in
    tasks, so that a policy trained on short tasks knows every word of the LoHo tasks."""
    from hwm.logic.codec import format_action
    from hwm.tasks import list_tasks, load_task

    out = list(_SENTENCE)
    for suite in ("short", "loho"):
        for name in list_tasks(suite):
            task = load_task(name)
            problem = task.problem()
            out.append(task.instruction)
            out.extend(problem.objects)
            for a in problem.ground_actions():
                out.append(format_action(a))
                out.append(action_sentence(format_action(a)))
    return out


class WordTokenizer:
    def __init__(self, vocab: list[str], max_tokens: int):
        if not vocab or vocab[:2] != [PAD, UNK]:
            raise HwmError("the vla vocabulary is empty or malformed (was the config's vocab set from the data?)")
        self.vocab, self.max_tokens = vocab, max_tokens
        self.index = {w: i for i, w in enumerate(vocab)}

    def __call__(self, texts: list[str], multiple_of: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
        """(ids [B, L] long, mask [B, L] bool): truncated to ``max_tokens`` and padded to the longest text
        of the batch (padding costs compute and, with the mask, changes nothing), rounded up to a multiple of
        ``multiple_of`` (fewer distinct shapes for a compiled model)."""
        ids = torch.zeros(len(texts), self.max_tokens, dtype=torch.long)
        mask = torch.zeros(len(texts), self.max_tokens, dtype=torch.bool)
        for i, t in enumerate(texts):
            w = [self.index.get(x, 1) for x in words(t)][: self.max_tokens]
            ids[i, : len(w)] = torch.tensor(w, dtype=torch.long)
            mask[i, : len(w)] = True
        keep = max(1, int(mask.sum(1).max()) if len(texts) else 1)
        keep = min(self.max_tokens, -(-keep // multiple_of) * multiple_of)
        return ids[:, :keep], mask[:, :keep]
