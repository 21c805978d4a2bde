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
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from transformers.models.qwen3.modeling_qwen3 import apply_rotary_pos_emb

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
                q_norm=a.q_norm.weight.detach(), k_norm=a.k_norm.weight.detach(), o=a.o_proj.weight.detach(),
                gate_up=torch.cat([m.gate_proj.weight, m.up_proj.weight]).detach(), down=m.down_proj.weight.detach()))
        self.split = (self.n_heads * self.head_dim, self.n_kv * self.head_dim, self.n_kv * self.head_dim)

    def _norm(self, x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        return F.rms_norm(x, (x.shape[-1],), w, self.eps)

    def _step(self, ids: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor, mask: torch.Tensor, cache: list,
              start: int) -> torch.Tensor:
        """Tokens ``ids`` (B, n) with rotary tables ``cos``/``sin`` (B, n, head_dim), written to cache slots
        start..start+n; ``mask`` (B, 1, n, start+n) says which cached keys each query sees. Returns the last
        position's logits (B, V)."""
        b, n = ids.shape
        h = self.lm.model.embed_tokens(ids)
        for w, (k_cache, v_cache) in zip(self.layers, cache, strict=True):
            q, k, v = F.linear(self._norm(h, w["w_in"]), w["qkv"]).split(self.split, dim=-1)
            q = self._norm(q.view(b, n, -1, self.head_dim), w["q_norm"]).transpose(1, 2)
            k = self._norm(k.view(b, n, -1, self.head_dim), w["k_norm"]).transpose(1, 2)
            q, k = apply_rotary_pos_emb(q, k, cos, sin)
            k_cache[:, :, start:start + n] = k
            v_cache[:, :, start:start + n] = v.view(b, n, -1, self.head_dim).transpose(1, 2)
            out = F.scaled_dot_product_attention(q, k_cache[:, :, :start + n], v_cache[:, :, :start + n],
                                                 attn_mask=mask, scale=self.scale, enable_gqa=True)
            h = h + F.linear(out.transpose(1, 2).reshape(b, n, -1), w["o"])
            gate, up = F.linear(self._norm(h, w["w_post"]), w["gate_up"]).chunk(2, dim=-1)
            h = h + F.linear(F.silu(gate) * up, w["down"])
        return self.lm.lm_head(self._norm(h[:, -1], self.lm.model.norm.weight))

    @torch.no_grad()
    def decode(self, prompts: list[list[int]], max_new_tokens: int, stop_ids: list[int], pad_id: int,
               temperature: float = 0.0, suppress_ids: list[int] | None = None,
               generator: torch.Generator | None = None, repeats: int = 1,
               owners: list[int] | None = None, suffixes: list[list[int]] | None = None,
               suppress_after: list[tuple[int, int]] | None = None, constraint=None) -> Decoded:
        """Continue each row's tokens. By default one row per prompt; ``repeats`` gives each prompt that many
        rows (prompt-major: p0, p0, ..., p1, ...); ``owners`` names each row's prompt instead and ``suffixes``
        adds tokens of its own after it. Each prompt is read once and its cache copied to its rows: the
        search samples 8 proposals from one prompt per beam, and judges every proposal with the beam's state
        as the shared head of its prompt; reading those ~200 tokens was most of the cost.
        ``suppress_ids`` are never generated; a pair (x, y) of ``suppress_after`` bans y right after x.
        ``constraint`` (a ``ReasonConstraint`` over these rows) says which tokens each row may produce next."""
        if repeats < 1:
            raise ValueError(f"repeats must be >= 1, got {repeats}")
        if owners is None:
            owners = [i for i in range(len(prompts)) for _ in range(repeats)]
        elif repeats != 1:
            raise ValueError("give repeats or owners, not both")
        if suffixes is not None and len(suffixes) != len(owners):
            raise ValueError(f"{len(suffixes)} suffixes for {len(owners)} rows")
        dev = self.lm.lm_head.weight.device
        p, lp = len(prompts), max(len(x) for x in prompts)
        ls = max((len(x) for x in suffixes), default=0) if suffixes is not None else 0
        length = lp + ls  # the prompt block (left-padded), then the suffix block (left-padded)
        total = length + max_new_tokens
        ids = torch.full((p, lp), pad_id, dtype=torch.long)
        valid_p = torch.zeros((p, lp), dtype=torch.bool)
        for i, x in enumerate(prompts):
            ids[i, lp - len(x):] = torch.tensor(x)
            valid_p[i, lp - len(x):] = True
        ids, valid_p = ids.to(dev), valid_p.to(dev)
        pos_p = (valid_p.long().cumsum(-1) - 1).clamp(min=0)
        cos_tab, sin_tab = self.lm.model.rotary_emb(self.lm.lm_head.weight[:1], torch.arange(total, device=dev)[None])
        cos_tab, sin_tab = cos_tab[0], sin_tab[0]  # (total, head_dim)
        dtype = self.lm.lm_head.weight.dtype
        cache = [(torch.zeros(p, self.n_kv, total, self.head_dim, dtype=dtype, device=dev),
                  torch.zeros(p, self.n_kv, total, self.head_dim, dtype=dtype, device=dev)) for _ in self.layers]
        causal = torch.ones(lp, lp, dtype=torch.bool, device=dev).tril()
        eye = torch.eye(lp, dtype=torch.bool, device=dev)
        mask = (causal[None] & valid_p[:, None, :]) | eye[None]
        logits = self._step(ids, cos_tab[pos_p], sin_tab[pos_p], mask[:, None], cache, 0)
        rows = torch.tensor(owners, dtype=torch.long, device=dev)
        b = len(owners)
        if b != p or bool((rows != torch.arange(p, device=dev)).any()):  # copy each prompt's cache to its rows
            logits = logits[rows]
            cache = [(k[rows], v[rows]) for k, v in cache]
        valid = torch.zeros((b, total), dtype=torch.bool, device=dev)
        valid[:, :lp] = valid_p[rows]
        sids = torch.full((b, ls), pad_id, dtype=torch.long)
        for i, x in enumerate(suffixes or []):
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
            suffix_logits = self._step(sids.to(dev), cos_tab[pos[:, lp:]], sin_tab[pos[:, lp:]], mask_s[:, None],
                                       cache, lp)
            has = torch.tensor([bool(x) for x in suffixes], device=dev)
            logits = torch.where(has[:, None], suffix_logits, logits)  # an empty suffix continues its prompt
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
        last_pos = pos[:, -1]
        steps = 0
        for t in range(max_new_tokens):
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
            valid[:, length + t] = ~was_done  # a finished row's pads stay masked
            last_pos = last_pos + 1
            step_mask = valid[:, None, None, :length + t + 1].clone()
            step_mask[:, :, :, length + t] = True  # every row sees its own new token
            at = last_pos[:, None]
            logits = self._step(nxt[:, None], cos_tab[at], sin_tab[at], step_mask, cache, length + t)
        tokens = []
        for row in out[:, :steps].tolist():
            kept = []
            for tok in row:
                kept.append(tok)
                if tok in stop_ids:
                    break
            tokens.append([tok for tok in kept if tok != pad_id])
        return Decoded(tokens, first)
