"""The logical world model M_L: a causal language model over canonical CoT text.

One network plays both roles of the paper: M_L^search continues a ``<propose>`` prompt with the
next action and its effects; M_L^eval continues a ``<judge>`` prompt with a verdict, the goal
progress and the steps left. Tiny scale: a random-init ``Qwen3ForCausalLM`` with our tokenizer;
paper scale: a local Qwen3 checkpoint with LoRA (peft) and the Qwen3 chat format.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn
from transformers import PreTrainedTokenizerBase, Qwen3Config, Qwen3ForCausalLM

from hwm.data.traces import with_missing
from hwm.models.common.legacy import legacy_converter
from hwm.models.io import CheckpointError, load_parts, load_weights, save_parts, save_weights
from hwm.models.lwm.configuration_lwm import (
    ABSENT,
    CLASSES,
    DERIVED,
    REMOVED,
    LwmConfig,
    LwmInferenceConfig,
    LwmTrainingConfig,
)

VERDICT_WORDS = ("ok", "detour", "inapplicable", "inconsistent")
IGNORE = -100


@dataclass
class Judgement:
    p_ok: float
    verdict: str
    left: int | None
    text: str


_LEGACY = legacy_converter(CLASSES, DERIVED, REMOVED, ABSENT)


class LogicalWorldModel(nn.Module):
    """``training`` is kept so that a saved model records how it was trained (its seed also seeds the
    initial weights); ``inference``: how it decodes."""

    def __init__(self, cfg: LwmConfig, tokenizer: PreTrainedTokenizerBase, lm: nn.Module | None = None,
                 training: LwmTrainingConfig | None = None, inference: LwmInferenceConfig | None = None):
        super().__init__()
        self.cfg, self.tokenizer = cfg, tokenizer
        self.training_cfg = training or LwmTrainingConfig()
        self.inference = inference or LwmInferenceConfig()
        if lm is None:
            lm = self._build_lm(cfg, tokenizer, self.training_cfg.seed)
        self.lm = lm
        self.source = "(not loaded from a folder)"  # the folder it was loaded from: errors name it

    # ------------------------------------------------------------------ construction
    @staticmethod
    def _build_lm(cfg: LwmConfig, tokenizer: PreTrainedTokenizerBase, seed: int) -> nn.Module:
        if cfg.backbone == "tiny":
            qcfg = Qwen3Config(
                vocab_size=len(tokenizer), hidden_size=cfg.hidden_size, intermediate_size=cfg.intermediate_size,
                num_hidden_layers=cfg.num_layers, num_attention_heads=cfg.num_heads,
                num_key_value_heads=cfg.num_kv_heads, head_dim=cfg.head_dim,
                max_position_embeddings=max(cfg.max_length, 512) * 2, tie_word_embeddings=True,
                pad_token_id=tokenizer.pad_token_id, eos_token_id=tokenizer.eos_token_id,
                bos_token_id=tokenizer.bos_token_id,
            )
            torch.manual_seed(seed)
            return Qwen3ForCausalLM(qcfg)
        from transformers import AutoModelForCausalLM

        path = Path(cfg.pretrained_path or "")
        if not path.is_dir():
            raise CheckpointError(f"pretrained lwm backbone not found at {path} (a local folder is needed; "
                                  "nothing is downloaded)")
        lm = AutoModelForCausalLM.from_pretrained(str(path), torch_dtype=torch.bfloat16)
        if cfg.lora_rank:
            from peft import LoraConfig, get_peft_model

            lm = get_peft_model(lm, LoraConfig(r=cfg.lora_rank, lora_alpha=cfg.lora_alpha,
                                               lora_dropout=cfg.lora_dropout, target_modules=cfg.lora_targets,
                                               task_type="CAUSAL_LM"))
        return lm

    @property
    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.lm.parameters())

    # ------------------------------------------------------------------ text <-> ids
    def prompt_ids(self, prompt: str) -> list[int]:
        tok = self.tokenizer
        if self.cfg.prompt_missing:
            prompt = with_missing(prompt)
        if self.cfg.chat_format:
            return tok.apply_chat_template([{"role": "user", "content": prompt}], add_generation_prompt=True,
                                           tokenize=True)
        return [tok.bos_token_id, *tok(prompt, add_special_tokens=False)["input_ids"]]

    def completion_ids(self, completion: str) -> list[int]:
        ids = self.tokenizer(completion, add_special_tokens=False)["input_ids"]
        return [*ids, self.tokenizer.eos_token_id]

    def encode(self, prompt: str, completion: str) -> tuple[list[int], list[int]] | None:
        """input ids and labels (loss only on the completion); None if too long."""
        p, c = self.prompt_ids(prompt), self.completion_ids(completion)
        if len(p) + len(c) > self.cfg.max_length:
            return None
        return p + c, [IGNORE] * len(p) + c

    def collate(self, examples: list[tuple[list[int], list[int]]]) -> dict[str, torch.Tensor]:
        n = max(len(ids) for ids, _ in examples)
        pad = self.tokenizer.pad_token_id
        ids = torch.full((len(examples), n), pad, dtype=torch.long)
        labels = torch.full((len(examples), n), IGNORE, dtype=torch.long)
        mask = torch.zeros((len(examples), n), dtype=torch.long)
        for i, (x, y) in enumerate(examples):
            ids[i, : len(x)], labels[i, : len(y)], mask[i, : len(x)] = torch.tensor(x), torch.tensor(y), 1
        return {"input_ids": ids, "labels": labels, "attention_mask": mask}

    def loss(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.lm(**batch).loss

    # ------------------------------------------------------------------ inference
    def _left_pad(self, prompts: list[list[int]]) -> tuple[torch.Tensor, torch.Tensor]:
        n = max(len(p) for p in prompts)
        pad = self.tokenizer.pad_token_id
        ids = torch.full((len(prompts), n), pad, dtype=torch.long)
        mask = torch.zeros((len(prompts), n), dtype=torch.long)
        for i, p in enumerate(prompts):
            ids[i, n - len(p):], mask[i, n - len(p):] = torch.tensor(p), 1
        dev = next(self.lm.parameters()).device
        return ids.to(dev), mask.to(dev)

    def _stop_ids(self, stop_word: str | None) -> list[int]:
        ids = [self.tokenizer.eos_token_id]
        if stop_word:
            vocab = self.tokenizer.get_vocab()
            if stop_word in vocab:  # our tokenizer: the word is one token
                ids.append(vocab[stop_word])
        return ids

    def absent_object_tokens(self, objects: list[str]) -> list[list[int]] | None:
        """Token sequences of object names that are not in the problem, to forbid while decoding: the
        class names the problem lacks (``[ketchup]``), and for a class it has, the indices it lacks
        (``[butter, ##_2]`` when only ``butter_1`` is there).

        Constrained decoding in the spirit of the strict codec: a tiny model otherwise names objects
        of other scenes it saw in training (measured on the long random problems: in some states half the
        proposals named a ``black_bowl_2`` the scene did not have). Only for our tokenizer, where an
        object's class name is one token (``butter`` ``##_1``); a pretrained tokenizer is left unconstrained.
        """
        if self.cfg.backbone != "tiny":
            return None
        from hwm.models.lwm.tokenizer_lwm import object_vocabulary, split_word

        vocab = self.tokenizer.get_vocab()
        present = {split_word(o)[0] for o in objects}
        names = {n: split_word(n) for n in object_vocabulary()}
        absent = sorted({pieces[0] for pieces in names.values()} - present)
        banned: set[tuple[int, ...]] = {(vocab[h],) for h in absent if h in vocab}
        if self.cfg.style != "language":
            known = set(objects)
            for name, (head, *rest) in names.items():
                if head in present and name not in known and len(rest) == 1 and rest[0] in vocab:
                    banned.add((vocab[head], vocab[rest[0]]))
        else:
            # Sentences name objects word by word ("the bbq sauce 1"): ban the words that only absent
            # objects have ("bbq", not "sauce" while the tomato sauce is on the table).
            keep = {w for h in present for w in h.split("_")}
            banned |= {(vocab[w],) for h in absent for w in h.split("_") if w not in keep and w in vocab}
        return [list(w) for w in sorted(banned)] or None

    @torch.no_grad()
    def generate(self, prompts: list[str], num_samples: int = 1, temperature: float = 0.0,
                 max_new_tokens: int = 96, stop_word: str | None = None, seed: int | None = None,
                 bad_words_ids: list[list[int]] | None = None,
                 reason_atoms: list[list[str]] | None = None) -> list[list[str]]:
        """``num_samples`` continuations per prompt (greedy when temperature is 0); ``bad_words_ids``
        are token sequences never generated; with ``reason_atoms`` (atom texts per prompt) every positive
        reason of a ``because`` field is one of its prompt's atoms (hwm/models/lwm/constrain_lwm.py)."""
        self.lm.eval()
        sample = temperature > 0
        per = num_samples if sample else 1
        constraint = self._reasons(reason_atoms, [i for i in range(len(prompts)) for _ in range(per)])
        fast = self._fast_decoder()
        if fast is not None:
            prompt_ids = [self.prompt_ids(p) for p in prompts]
            gen = torch.Generator().manual_seed(seed) if seed is not None else None
            suppress = sorted({w[0] for w in bad_words_ids or [] if len(w) == 1})
            pairs = sorted({(w[0], w[1]) for w in bad_words_ids or [] if len(w) == 2})
            if any(len(w) not in (1, 2) for w in bad_words_ids or []):
                raise ValueError("the fast decoder bans single tokens and token pairs only (bad_words_ids of "
                                 "length 1 or 2)")
            from hwm.models.lwm.decode_lwm import NonFiniteOutput

            try:
                dec = fast.decode(prompt_ids, max_new_tokens, self._stop_ids(stop_word), self.tokenizer.pad_token_id,
                                  temperature, suppress, gen, repeats=per, suppress_after=pairs, constraint=constraint,
                                  head_before=self._head_boundary())
            except NonFiniteOutput as err:
                raise NonFiniteOutput(f"logical world model {self.source}: {err}; its weights or its prompt are "
                                      "corrupt") from None
            texts = self.tokenizer.batch_decode(dec.tokens, skip_special_tokens=True)
            groups = [texts[i * per:(i + 1) * per] for i in range(len(prompts))]
            return [g * (num_samples if not sample else 1) for g in groups]
        ids, mask = self._left_pad([self.prompt_ids(p) for p in prompts])
        if seed is not None:
            torch.manual_seed(seed)
        try:
            out = self.lm.generate(
                input_ids=ids, attention_mask=mask, max_new_tokens=max_new_tokens, do_sample=sample,
                temperature=temperature if sample else None, top_p=None, top_k=None,
                num_return_sequences=num_samples if sample else 1, eos_token_id=self._stop_ids(stop_word),
                pad_token_id=self.tokenizer.pad_token_id, bad_words_ids=bad_words_ids,
                prefix_allowed_tokens_fn=None if constraint is None else
                lambda row, seq: constraint.prefix_allowed(row, seq[ids.shape[1]:].tolist()),
            )
        except RuntimeError as err:
            if "inf" not in str(err) or "nan" not in str(err):  # torch.multinomial's message on NaN probabilities
                raise
            from hwm.models.lwm.decode_lwm import NonFiniteOutput

            raise NonFiniteOutput(f"logical world model {self.source}: the next-token probabilities are not finite "
                                  "(NaN or inf); its weights or its prompt are corrupt") from None
        texts = self.tokenizer.batch_decode(out[:, ids.shape[1]:], skip_special_tokens=True)
        groups = [texts[i * per:(i + 1) * per] for i in range(len(prompts))]
        return [g * (num_samples if not sample else 1) for g in groups]

    def _reasons(self, reason_atoms: list[list[str]] | None, owners: list[int]):
        if reason_atoms is None:
            return None
        from hwm.models.lwm.constrain_lwm import ReasonConstraint

        return ReasonConstraint(self.tokenizer, reason_atoms, owners, self.lm.lm_head.weight.shape[0])

    @torch.no_grad()
    def judge(self, prompts: list[str], max_new_tokens: int = 8) -> list[Judgement]:
        """M_L^eval: P(verdict = ok) from the first verdict token, then greedy steps left.

        ``left`` comes right after the verdict in the trace format, so decoding stops at the word
        ``progress`` (a few tokens) instead of writing out the goal progress.
        """
        self.lm.eval()
        prompt_ids = [self.prompt_ids(p) + self._verdict_prefix() for p in prompts]
        fast = self._fast_decoder()
        if fast is not None:
            heads, owners, suffixes = self._shared_heads(prompts, prompt_ids)
            dec = fast.decode(heads, max_new_tokens, self._stop_ids("progress"), self.tokenizer.pad_token_id,
                              owners=owners, suffixes=suffixes, head_before=self._head_boundary())
            first = torch.log_softmax(dec.first_logits.float(), dim=-1)
            texts = self.tokenizer.batch_decode(dec.tokens, skip_special_tokens=True)
        else:
            ids, mask = self._left_pad(prompt_ids)
            out = self.lm.generate(
                input_ids=ids, attention_mask=mask, max_new_tokens=max_new_tokens, do_sample=False,
                temperature=None, top_p=None, top_k=None, output_scores=True, return_dict_in_generate=True,
                eos_token_id=self._stop_ids("progress"), pad_token_id=self.tokenizer.pad_token_id,
            )
            first = torch.log_softmax(out.scores[0].float(), dim=-1)
            texts = self.tokenizer.batch_decode(out.sequences[:, ids.shape[1]:], skip_special_tokens=True)
        vocab = self.tokenizer.get_vocab()
        word_ids = [vocab.get(w) for w in VERDICT_WORDS]
        result = []
        for i, text in enumerate(texts):
            logp = [first[i, w].item() if w is not None else -math.inf for w in word_ids]
            z = torch.logsumexp(torch.tensor(logp), 0).item()
            p_ok = math.exp(logp[0] - z) if z > -math.inf else 0.0
            verdict = VERDICT_WORDS[max(range(4), key=lambda k: logp[k])]
            result.append(Judgement(p_ok, verdict, _parse_left(text), text.strip()))
        return result

    def _shared_heads(self, prompts: list[str], prompt_ids: list[list[int]]
                      ) -> tuple[list[list[int]], list[int], list[list[int]]]:
        """Judge prompts of one search step share their head (objects, goal, state) per beam: split each at
        ``<action>`` into a head read once and its own suffix. A prompt whose two token halves do not add up to
        its tokens (never seen with the word-level tokenizer) is kept whole."""
        heads: dict[tuple[int, ...], int] = {}
        owners, suffixes = [], []
        verdict = self._verdict_prefix()
        for text, ids in zip(prompts, prompt_ids, strict=True):
            cut = text.find("<action>")
            head, tail = (self.prompt_ids(text[:cut]), self.tokenizer(text[cut:], add_special_tokens=False)[
                "input_ids"] + verdict) if cut > 0 and not self.cfg.chat_format else (ids, [])
            if head + tail != ids:
                head, tail = ids, []
            owners.append(heads.setdefault(tuple(head), len(heads)))
            suffixes.append(tail)
        return [list(h) for h in heads], owners, suffixes

    def _fast_decoder(self):
        """Our KV-cached loop (``decode_lwm``) for the tiny float32 backbone when ``inference.fast_decode``;
        None for a pretrained / LoRA backbone, which goes through ``generate``."""
        if not self.inference.fast_decode or self.cfg.backbone != "tiny" or not isinstance(self.lm, Qwen3ForCausalLM):
            return None
        if getattr(self, "_fast", None) is None:
            from hwm.models.lwm.decode_lwm import FastDecoder

            self._fast = FastDecoder(self.lm)
        return self._fast

    def _head_boundary(self) -> int | None:
        """The token after which prompts differ within one search: ``<state>`` (objects and goal come before it)."""
        if not hasattr(self, "_boundary"):  # the tokenizer is fixed once loaded; get_vocab() builds a dict
            self._boundary = self.tokenizer.get_vocab().get("<state>")
        return self._boundary

    def _verdict_prefix(self) -> list[int]:
        return self.tokenizer(" verdict:", add_special_tokens=False)["input_ids"]

    # ------------------------------------------------------------------ save / load
    def save(self, folder: str | Path) -> None:
        folder = Path(folder)
        save_parts(folder, self.cfg.type, {"model": self.cfg, "training": self.training_cfg,
                                           "inference": self.inference}, {"vocab_size": len(self.tokenizer)})
        self.tokenizer.save_pretrained(str(folder))
        if self.cfg.backbone == "tiny":
            save_weights(folder, self.lm)
        else:  # only the adapter (or the full weights when rank 0) is ours to save
            self.lm.save_pretrained(str(folder / "backbone"), safe_serialization=True)

    @classmethod
    def load(cls, folder: str | Path) -> LogicalWorldModel:
        from hwm.models.lwm.tokenizer_lwm import load_tokenizer

        folder = Path(folder)
        parts, derived = load_parts(folder, LwmConfig.type, CLASSES, legacy=_LEGACY)
        cfg = parts["model"]
        if not (folder / "tokenizer.json").is_file():
            raise CheckpointError(f"{folder}: tokenizer.json is missing")
        tokenizer = load_tokenizer(folder)
        vocab = derived.get("vocab_size")
        if vocab and len(tokenizer) != vocab:
            raise CheckpointError(f"{folder}: tokenizer has {len(tokenizer)} tokens, config says {vocab}")
        model = cls(cfg, tokenizer, training=parts["training"], inference=parts["inference"])
        if cfg.backbone == "tiny":
            load_weights(folder, model.lm)
        else:
            from peft import PeftModel

            base = model.lm.get_base_model() if hasattr(model.lm, "get_base_model") else model.lm
            model.lm = PeftModel.from_pretrained(base, str(folder / "backbone"))
        model.source = str(folder)
        return model


def _parse_left(text: str) -> int | None:
    # "ok | left: 4 | progress: 1/3" (or cut after "left: 4 | progress")
    for part in text.split("|"):
        part = part.strip()
        if part.startswith("left:"):
            try:
                return int(part.split(":", 1)[1].strip().split()[0])
            except (ValueError, IndexError):
                return None
    return None
