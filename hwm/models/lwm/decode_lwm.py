"""KV-cached decoding for the tiny Qwen3 logical world model, without ``generate()``'s per-token overhead.

On this CPU a forward of the 1.65M-parameter model for one new token took ~7 ms inside ``transformers``'
``generate`` (cProfile of LoHo planning), most of it per-call Python overhead (cache objects, mask
builders, logits processors, module hooks) rather than matmuls. This loop reads the same weights (the
``Qwen3ForCausalLM``'s modules) and does only the arithmetic: RMSNorm, q/k norms, rotary tables from the
model's own ``rotary_emb``, scaled-dot-product attention against a preallocated cache, SiLU-gated MLP
(benchmarks/bench_lwm.py compares both paths). Greedy output
equals ``generate``'s (tests); sampling is plain temperature sampling over the full vocabulary.

Left-padded batches: a pad position attends only to itself (its row is never all-masked, so nothing
turns NaN) and no real position attends to a pad.

Rows that have the same tokens so far (the search's 8 samples of one prompt, until they draw different
tokens) share one cache slot and one forward pass; each row still samples its own next token from the
slot's logits, so the output is the same as decoding every row on its own (tests). Of the search's sampled
row-steps only about one in five had a history no other row of its prompt had (LoHo and 10-step goals,
shipped model), so most of a step's rows were recomputing another row's token.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from hwm.errors import HwmError


class NonFiniteOutput(HwmError):
    """The model computed NaN or inf where it samples (weights that overflow, or corrupt inputs)."""


@dataclass
class Decoded:
    tokens: list[list[int]]  # new tokens per row, up to and including its stop token
    first_logits: torch.Tensor  # (B, V) logits of the first new token (before any suppression)


class FastDecoder:
    """``decode(prompts, ...)`` for a ``Qwen3ForCausalLM`` (float32, no adapters). The weights are read
    once: q/k/v and gate/up are concatenated into one matmul each (the model's own tensors stay as they are;
    build a new decoder after changing them)."""

    def __init__(self, lm) -> None:
        self.lm = lm
        c = lm.config
        self.eps = c.rms_norm_eps
        self.n_heads, self.n_kv, self.head_dim = c.num_attention_heads, c.num_key_value_heads, c.head_dim
        self.scale = c.head_dim ** -0.5
        self.layers = []
        for lyr in lm.model.layers:
            a, m = lyr.self_attn, lyr.mlp
            self.layers.append(dict(
                w_in=lyr.input_layernorm.weight.detach(), w_post=lyr.post_attention_layernorm.weight.detach(),
                qkv=torch.cat([a.q_proj.weight, a.k_proj.weight, a.v_proj.weight]).detach(),
                # q and k heads are normed (each with its own weight) and rotated in one tensor
                qk_norm=torch.cat([a.q_norm.weight.expand(self.n_heads, -1),
                                   a.k_norm.weight.expand(self.n_kv, -1)]).detach(),
                o=a.o_proj.weight.detach(),
                gate_up=torch.cat([m.gate_proj.weight, m.up_proj.weight]).detach(), down=m.down_proj.weight.detach()))
        self.qk_dim = (self.n_heads + self.n_kv) * self.head_dim
        self.half = self.head_dim // 2
        # rotate_half(x) = cat(-x2, x1) = roll(x, half) * sign: one op instead of two slices, a negation and a cat
        w = lm.lm_head.weight
        self.rotate_sign = torch.cat([-torch.ones(self.half), torch.ones(self.head_dim - self.half)]).to(w)
        self.heads: dict[tuple[int, ...], list] = {}  # prompt heads already read (see decode's head_before)

    def _norm(self, x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        return F.rms_norm(x, (x.shape[-1],), w, self.eps)

    def _step(self, ids: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor, mask: torch.Tensor, cache: list,
              start: int) -> torch.Tensor:
        """Tokens ``ids`` (B, n) with rotary tables ``cos``/``sin`` (B, n, head_dim), written to cache slots
        start..start+n; ``mask`` (B, 1, n, start+n) says which cached keys each query sees. Returns the last
        position's logits (B, V)."""
        b, n = ids.shape
        h = F.embedding(ids, self.lm.model.embed_tokens.weight)
        cos, sin = cos[:, :, None], (sin * self.rotate_sign)[:, :, None]  # (B, n, 1, head_dim)
        heads = self.n_heads
        for w, (k_cache, v_cache) in zip(self.layers, cache, strict=True):
            x = F.linear(self._norm(h, w["w_in"]), w["qkv"])
            qk = x[..., :self.qk_dim].view(b, n, -1, self.head_dim)
            qk = F.rms_norm(qk, (self.head_dim,), None, self.eps) * w["qk_norm"]
            qk = qk * cos + qk.roll(self.half, -1) * sin
            q, k = qk[:, :, :heads].transpose(1, 2), qk[:, :, heads:].transpose(1, 2)
            k_cache[:, :, start:start + n] = k
            v_cache[:, :, start:start + n] = x[..., self.qk_dim:].view(b, n, -1, self.head_dim).transpose(1, 2)
            out = F.scaled_dot_product_attention(q, k_cache[:, :, :start + n], v_cache[:, :, :start + n],
                                                 attn_mask=mask, scale=self.scale, enable_gqa=True)
            h = h + F.linear(out.transpose(1, 2).reshape(b, n, -1), w["o"])
            gate, up = F.linear(self._norm(h, w["w_post"]), w["gate_up"]).chunk(2, dim=-1)
            h = h + F.linear(F.silu(gate) * up, w["down"])
        return F.linear(self._norm(h[:, -1], self.lm.model.norm.weight), self.lm.lm_head.weight)

    def _head(self, tokens: tuple[int, ...], cos_tab: torch.Tensor, sin_tab: torch.Tensor) -> list:
        """The keys and values of a prompt head (positions 0..n-1), computed once and kept for the next calls."""
        if tokens not in self.heads:
            n, w = len(tokens), self.lm.lm_head.weight
            dev = w.device
            cache = [(torch.zeros(1, self.n_kv, n, self.head_dim, dtype=w.dtype, device=dev),
                      torch.zeros(1, self.n_kv, n, self.head_dim, dtype=w.dtype, device=dev)) for _ in self.layers]
            causal = torch.ones(n, n, dtype=torch.bool, device=dev).tril()
            self._step(torch.tensor([tokens], device=dev), cos_tab[None, :n], sin_tab[None, :n], causal[None, None],
                       cache, 0)
            self.heads[tokens] = [(k[0], v[0]) for k, v in cache]
            while len(self.heads) > 8:  # a search uses one head; keep the few newest
                self.heads.pop(next(iter(self.heads)))
        return self.heads[tokens]

    @staticmethod
    def _regroup(slot: torch.Tensor, nxt: torch.Tensor, done: torch.Tensor, cache: list, valid: torch.Tensor,
                 last_pos: torch.Tensor, written: int, pad_id: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """After a sampling step: rows of one slot that drew different tokens stop sharing a history. The first
        token drawn in a slot keeps it; each other one moves to a free slot (no live row reads it) with a copy of
        the history (cache up to position ``written``, validity, position). Returns each row's slot, each slot's
        next token and whether a live row reads the slot."""
        slot_l, nxt_l, done_l = slot.tolist(), nxt.tolist(), done.tolist()
        keep: dict[int, int] = {}  # slot -> the token that keeps it
        for s, tok, d in zip(slot_l, nxt_l, done_l, strict=True):
            if not d:
                keep.setdefault(s, tok)
        free = [x for x in range(valid.shape[0]) if x not in keep]
        to_slot: dict[tuple[int, int], int] = {}
        src, dst = [], []
        rows = [0] * len(slot_l)  # a finished row reads slot 0 (its output is padding from now on)
        for i, (s, tok, d) in enumerate(zip(slot_l, nxt_l, done_l, strict=True)):
            if d:
                continue
            if (s, tok) not in to_slot:
                if keep[s] == tok:
                    to_slot[s, tok] = s
                else:
                    to_slot[s, tok] = free.pop(0)
                    src.append(s)
                    dst.append(to_slot[s, tok])
            rows[i] = to_slot[s, tok]
        if src:
            s_t, d_t = torch.tensor(src, device=valid.device), torch.tensor(dst, device=valid.device)
            for k, v in cache:
                k[d_t, :, :written] = k[s_t, :, :written]
                v[d_t, :, :written] = v[s_t, :, :written]
            valid[d_t] = valid[s_t]
            last_pos[d_t] = last_pos[s_t]
        slots = max(to_slot.values()) + 1
        tokens = torch.full((slots,), pad_id, dtype=torch.long, device=valid.device)
        live = torch.zeros(slots, dtype=torch.bool, device=valid.device)
        for (_, tok), x in to_slot.items():
            tokens[x], live[x] = tok, True
        return torch.tensor(rows, dtype=torch.long, device=valid.device), tokens, live

    @torch.no_grad()
    def decode(self, prompts: list[list[int]], max_new_tokens: int, stop_ids: list[int], pad_id: int,
               temperature: float = 0.0, suppress_ids: list[int] | None = None,
               generator: torch.Generator | None = None, repeats: int = 1,
               owners: list[int] | None = None, suffixes: list[list[int]] | None = None,
               suppress_after: list[tuple[int, int]] | None = None, constraint=None,
               head_before: int | None = None) -> Decoded:
        """Continue each row's tokens. By default one row per prompt; ``repeats`` gives each prompt that many
        rows (prompt-major: p0, p0, ..., p1, ...); ``owners`` names each row's prompt instead and ``suffixes``
        adds tokens of its own after it. Each prompt is read once: the search samples 8 proposals from one
        prompt per beam, and judges every proposal with the beam's state as the shared head of its prompt;
        reading those ~200 tokens was most of the cost. Without suffixes a prompt's rows share its cache slot
        until their samples differ (``_regroup``); with suffixes each row gets a copy of its prompt's cache.
        ``suppress_ids`` are never generated; a pair (x, y) of ``suppress_after`` bans y right after x.
        ``constraint`` (a ``ReasonConstraint`` over these rows) says which tokens each row may produce next.
        ``head_before`` (a token id): the prompts' common head, up to that token's last place in it, is read once
        and kept for later calls (a search's prompts all start with the same objects and goal; only the state
        after them changes)."""
        if repeats < 1:
            raise ValueError(f"repeats must be >= 1, got {repeats}")
        if owners is None:
            owners = [i for i in range(len(prompts)) for _ in range(repeats)]
        elif repeats != 1:
            raise ValueError("give repeats or owners, not both")
        if suffixes is not None and len(suffixes) != len(owners):
            raise ValueError(f"{len(suffixes)} suffixes for {len(owners)} rows")
        dev = self.lm.lm_head.weight.device
        p = len(prompts)
        c = _head_length(prompts, head_before)
        lp = c + max(len(x) - c for x in prompts)
        ls = max((len(x) for x in suffixes), default=0) if suffixes is not None else 0
        length = lp + ls  # the shared head, the rest of each prompt (left-padded), the suffix block (left-padded)
        total = length + max_new_tokens
        ids = torch.full((p, lp), pad_id, dtype=torch.long)
        valid_p = torch.zeros((p, lp), dtype=torch.bool)
        valid_p[:, :c] = True
        for i, x in enumerate(prompts):
            ids[i, :c] = torch.tensor(x[:c], dtype=torch.long)
            ids[i, lp - len(x) + c:] = torch.tensor(x[c:])
            valid_p[i, lp - len(x) + c:] = True
        ids, valid_p = ids.to(dev), valid_p.to(dev)
        pos_p = (valid_p.long().cumsum(-1) - 1).clamp(min=0)
        cos_tab, sin_tab = self.lm.model.rotary_emb(self.lm.lm_head.weight[:1], torch.arange(total, device=dev)[None])
        cos_tab, sin_tab = cos_tab[0], sin_tab[0]  # (total, head_dim)
        dtype = self.lm.lm_head.weight.dtype
        rows = torch.tensor(owners, dtype=torch.long, device=dev)
        b = len(owners)
        # The cache holds one slot per distinct token history, not one per row (see _regroup): at most b.
        cap = max(p, b) if suffixes is None else b
        cache = [(torch.zeros(cap, self.n_kv, total, self.head_dim, dtype=dtype, device=dev),
                  torch.zeros(cap, self.n_kv, total, self.head_dim, dtype=dtype, device=dev)) for _ in self.layers]
        if c:
            head = self._head(tuple(prompts[0][:c]), cos_tab, sin_tab)
            for (k, v), (head_k, head_v) in zip(cache, head, strict=True):
                k[:p, :, :c], v[:p, :, :c] = head_k, head_v
        causal = torch.ones(lp, lp, dtype=torch.bool, device=dev).tril()
        eye = torch.eye(lp, dtype=torch.bool, device=dev)
        mask = (causal[None] & valid_p[:, None, :]) | eye[None]
        logits = self._step(ids[:, c:], cos_tab[pos_p[:, c:]], sin_tab[pos_p[:, c:]], mask[:, None, c:],
                            [(k[:p], v[:p]) for k, v in cache], c)
        valid = torch.zeros((cap, total), dtype=torch.bool, device=dev)  # per slot: which positions hold a token
        if suffixes is None:  # the rows of a prompt share its slot until their samples differ
            slot = rows
            valid[:p, :lp] = valid_p
            last_pos = torch.zeros(cap, dtype=torch.long, device=dev)
            last_pos[:p] = pos_p[:, -1]
        else:  # every row its own slot: copy each prompt's cache to its rows, then read the row's suffix
            logits = logits[rows]
            cache = [(k[:p][rows], v[:p][rows]) for k, v in cache]
            slot = torch.arange(b, device=dev)
            valid[:, :lp] = valid_p[rows]
            sids = torch.full((b, ls), pad_id, dtype=torch.long)
            for i, x in enumerate(suffixes):
                if x:
                    sids[i, ls - len(x):] = torch.tensor(x)
                    valid[i, length - len(x):length] = True
            pos = (valid[:, :length].long().cumsum(-1) - 1).clamp(min=0)
            if ls:
                # A suffix token at lp + j sees the valid keys up to lp + j, and itself (pads see only themselves).
                causal_s = torch.ones(ls, length, dtype=torch.bool, device=dev).tril(diagonal=lp)
                self_s = torch.zeros(ls, length, dtype=torch.bool, device=dev)
                self_s[:, lp:] = torch.eye(ls, dtype=torch.bool, device=dev)
                mask_s = (causal_s[None] & valid[:, None, :length]) | self_s[None]
                suffix_logits = self._step(sids.to(dev), cos_tab[pos[:, lp:]], sin_tab[pos[:, lp:]],
                                           mask_s[:, None], cache, lp)
                has = torch.tensor([bool(x) for x in suffixes], device=dev)
                logits = torch.where(has[:, None], suffix_logits, logits)  # an empty suffix continues its prompt
            last_pos = pos[:, -1].clone()
        slot_logits = logits
        logits = slot_logits[slot]
        first = logits.clone()
        suppress = torch.tensor(suppress_ids or [], dtype=torch.long, device=dev)
        after = None
        if suppress_after:
            vocab = logits.shape[-1]
            after = torch.zeros(vocab, vocab, dtype=torch.bool, device=dev)
            after[tuple(torch.tensor(suppress_after, dtype=torch.long, device=dev).T)] = True
        prev = torch.full((b,), pad_id, dtype=torch.long, device=dev)  # nothing is banned after the prompt
        stops = torch.tensor(stop_ids, dtype=torch.long, device=dev)
        done = torch.zeros(b, dtype=torch.bool, device=dev)
        out = torch.full((b, max_new_tokens), pad_id, dtype=torch.long, device=dev)
        steps = 0
        for t in range(max_new_tokens):
            if t:
                logits = slot_logits[slot]  # rows that share a history share its logits; each samples its own
            if len(suppress):
                logits[:, suppress] = -torch.inf
            if after is not None:
                logits = logits.masked_fill(after[prev], -torch.inf)
            allowed = constraint.allowed() if constraint is not None else None
            if allowed is not None:
                logits = logits.masked_fill(~allowed.to(dev), -torch.inf)
            if temperature > 0:
                probs = torch.softmax(logits.float() / temperature, dim=-1)
                if not bool(torch.isfinite(probs).all()):  # torch.multinomial would stop with a traceback
                    raise NonFiniteOutput(f"the next-token probabilities of decoding step {t} are not finite "
                                          "(NaN or inf)")
                nxt = torch.multinomial(probs, 1, generator=generator).squeeze(1)
            else:
                nxt = logits.argmax(-1)
            was_done = done
            nxt = torch.where(was_done, torch.full_like(nxt, pad_id), nxt)
            out[:, t] = nxt
            prev = nxt
            if constraint is not None:
                constraint.advance(nxt.tolist())
            steps = t + 1
            done = was_done | torch.isin(nxt, stops)
            if bool(done.all()) or t == max_new_tokens - 1:
                break
            slot, tokens, live = self._regroup(slot, nxt, done, cache, valid, last_pos, length + t, pad_id)
            slots = len(tokens)
            valid[:slots, length + t] = live  # a slot no live row reads stays masked
            last_pos[:slots] += 1
            step_mask = valid[:slots, None, None, :length + t + 1].clone()
            step_mask[:, :, :, length + t] = True  # every slot sees its own new token
            at = last_pos[:slots, None]
            slot_logits = self._step(tokens[:, None], cos_tab[at], sin_tab[at], step_mask,
                                     [(k[:slots], v[:slots]) for k, v in cache], length + t)
        tokens = []
        for row in out[:, :steps].tolist():
            kept = []
            for tok in row:
                kept.append(tok)
                if tok in stop_ids:
                    break
            tokens.append([tok for tok in kept if tok != pad_id])
        return Decoded(tokens, first)


def _head_length(prompts: list[list[int]], boundary: int | None) -> int:
    """Length of the prompts' common head that ends right before the last ``boundary`` token inside it (0: none)."""
    if boundary is None:
        return 0
    common = 0
    for column in zip(*prompts, strict=False):
        if any(t != column[0] for t in column):
            break
        common += 1
    head = prompts[0][:common]
    return max((i for i, t in enumerate(head) if t == boundary), default=0)
