"""The guided VLA: three Gemma experts sharing one attention per layer (pi0.5-style), read top to bottom.

Token layout (one row per sample)::

    understanding  [CLS] img(agentview) img(wrist) q text(a_{m+1})      ar = 0 0 ... 0
    goal           f^{m+1} tokens (hwm variant only)                    ar = 1 0 ... 0
    action         k noisy actions, each fused with the flow time t     ar = 1 0 ... 0

Token i attends to token j iff cumsum(ar)[j] <= cumsum(ar)[i] (and both are real, not padding), so
understanding sees only itself, goal sees understanding + goal, action sees everything
(``make_att_2d_masks``, the one place the mask is built; docs/architecture.md).
Each expert has its own weights (norms, Q/K/V/O, MLP); per layer the experts' Q/K/V are concatenated
along the sequence and attend jointly. Because the prefix (understanding + goal) never attends to
actions, its keys/values are computed once per chunk and reused by every Euler step.

Time conditioning: concatenation (pi0): each action token is MLP([W a_i, sincos(t)]).
Completion head: an MLP on the final [CLS] state, logit of "is a_{m+1} done?".
Grounding head: an MLP on [CLS] regressing where a_{m+1}'s object is, relative to the gripper; its loss
forces the understanding expert to find the named object in the image.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn
from transformers import GemmaConfig, GemmaModel
from transformers.models.gemma.modeling_gemma import apply_rotary_pos_emb

from hwm.errors import HwmError
from hwm.models.common.flow import flow_loss, noisy_input, sample_time
from hwm.models.vla.configuration_vla import VlaConfig, VlaDerived


# ----------------------------------------------------------------------------- attention mask
def make_att_2d_masks(pad: torch.Tensor, ar: torch.Tensor) -> torch.Tensor:
    """[B, T, T] bool: i may attend to j iff cumsum(ar)[j] <= cumsum(ar)[i] and both are real tokens.

    A padding row attends to itself only (keeps softmax finite; nothing real attends to it)."""
    cs = torch.cumsum(ar.long(), dim=1)
    att = cs[:, None, :] <= cs[:, :, None]
    att = att & pad[:, None, :] & pad[:, :, None]
    eye = torch.eye(pad.shape[1], dtype=torch.bool, device=pad.device)[None]
    return att | (eye & ~pad[:, :, None])


def block_ar(lengths: list[int], starts_block: list[bool], batch: int, device=None) -> torch.Tensor:
    parts = []
    for n, first in zip(lengths, starts_block, strict=True):
        a = torch.zeros(n, dtype=torch.bool, device=device)
        if first and n:
            a[0] = True
        parts.append(a)
    return torch.cat(parts)[None].expand(batch, -1)


# ----------------------------------------------------------------------------- inputs
class ConvTokenizer(nn.Module):
    """Raw pixels -> grid x grid patch tokens + one spatial-softmax keypoint token, per camera.

    With ``film_text`` the instruction modulates the conv features before the last block (FiLM, as in
    RT-1's language-conditioned image tokenizer): the keypoints can then track *the named* object
    instead of whatever is salient, and pooling no longer averages it away with its neighbours."""

    FILM_AFTER = 8  # index in ``net`` after which FiLM applies (the third block's activation)

    def __init__(self, cfg: VlaConfig, width: int):
        super().__init__()
        c = cfg.conv_channels
        self.film = None
        if cfg.film_text:
            self.film = nn.Linear(width, 2 * c[2])
            nn.init.zeros_(self.film.weight)  # starts as the identity (warm starts keep their behaviour)
            nn.init.zeros_(self.film.bias)
        self.net = nn.Sequential(
            nn.Conv2d(3, c[0], 5, 2, 2), nn.GroupNorm(4, c[0]), nn.SiLU(),
            nn.Conv2d(c[0], c[1], 3, 2, 1), nn.GroupNorm(4, c[1]), nn.SiLU(),
            nn.Conv2d(c[1], c[2], 3, 2, 1), nn.GroupNorm(4, c[2]), nn.SiLU(),
            nn.Conv2d(c[2], c[2], 3, 1, 1), nn.GroupNorm(4, c[2]), nn.SiLU(),
        )
        self.grid = cfg.image_grid
        self.patch = nn.Linear(c[2], width)
        self.kp = nn.Conv2d(c[2], cfg.keypoints, 1)
        self.kp_proj = nn.Linear(2 * cfg.keypoints, width)
        self.pos = nn.Parameter(torch.randn(self.grid * self.grid + 1, width) * 0.02)

    @property
    def num_tokens(self) -> int:
        return self.grid * self.grid + 1

    def forward(self, img: torch.Tensor, text: torch.Tensor | None = None) -> torch.Tensor:
        """img [B, 3, S, S] in [0, 1]; text [B, W], a summary of the instruction (FiLM only)."""
        f = (img - 0.5) / 0.25
        for i, layer in enumerate(self.net):
            f = layer(f)
            if i == self.FILM_AFTER and self.film is not None:
                if text is None:
                    raise HwmError("this image tokenizer is text-conditioned (film_text): pass the text summary")
                gamma, beta = self.film(text)[:, :, None, None].chunk(2, dim=1)
                f = f * (1 + gamma) + beta  # [B, C, h, w]
        h, w = f.shape[-2:]
        patches = F.adaptive_avg_pool2d(f, self.grid).flatten(2).transpose(1, 2)  # [B, g*g, C]
        logits = self.kp(f).flatten(2)  # [B, K, h*w]
        att = logits.softmax(-1)
        self.last_keypoint_logits = logits  # for the grounding loss
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, h, device=f.device), torch.linspace(-1, 1, w, device=f.device),
                                indexing="ij")
        kx, ky = att @ xs.reshape(-1, 1), att @ ys.reshape(-1, 1)  # [B, K, 1]
        kxy = torch.cat([kx, ky], -1)
        kp = self.kp_proj(kxy.flatten(1))[:, None]
        # Keypoints in image coordinates ([-1, 1] across the image; the grid above spans cell centres).
        self.last_keypoints = ((kxy + 1) * (h - 1) / 2 + 0.5) * 2 / h - 1  # [B, K, 2], for the loss
        return torch.cat([self.patch(patches), kp], 1) + self.pos


def heatmap_target(px: torch.Tensor, side: int) -> torch.Tensor:
    """Image positions [B, 2] in [-1, 1] (x right, y down) -> [B, side*side] weights on a side x side grid
    of cell centres: bilinear, so the weighted mean of the centres is the position (clamped inside)."""
    g = ((px + 1) / 2 * side - 0.5).clamp(0, side - 1)  # continuous cell coordinates
    lo = g.floor().clamp(max=side - 2).long() if side > 1 else g.floor().long()
    w = g - lo
    out = torch.zeros(px.shape[0], side, side, device=px.device)
    b = torch.arange(px.shape[0], device=px.device)
    for dy in (0, 1):
        for dx in (0, 1):
            wy = w[:, 1] if dy else 1 - w[:, 1]
            wx = w[:, 0] if dx else 1 - w[:, 0]
            out.index_put_((b, (lo[:, 1] + dy).clamp(max=side - 1), (lo[:, 0] + dx).clamp(max=side - 1)),
                           wy * wx, accumulate=True)
    return out.flatten(1)


def pool_tokens(tokens: torch.Tensor, max_tokens: int) -> torch.Tensor:
    """Average-pool a square grid of N tokens [B, N, D] down to at most ``max_tokens``."""
    n = tokens.shape[1]
    if n <= max_tokens:
        return tokens
    g, out = math.isqrt(n), math.isqrt(max_tokens)
    if g * g != n:
        raise HwmError(f"cannot pool {n} goal tokens (not a square grid) to {max_tokens}")
    x = tokens.transpose(1, 2).reshape(tokens.shape[0], -1, g, g)
    return F.adaptive_avg_pool2d(x, out).flatten(2).transpose(1, 2)


def sincos_time(t: torch.Tensor, dim: int, min_period: float = 4e-3, max_period: float = 4.0) -> torch.Tensor:
    """openpi's sine-cosine embedding of the flow time t in [0, 1] -> [B, dim]."""
    frac = torch.linspace(0.0, 1.0, dim // 2, device=t.device)
    period = min_period * (max_period / min_period) ** frac
    x = t[:, None] * (2 * math.pi / period)[None]
    return torch.cat([torch.sin(x), torch.cos(x)], -1)


def _gemma(cfg: VlaConfig, width: int, mlp: int, vocab: int) -> GemmaModel:
    gc = GemmaConfig(vocab_size=max(vocab, 2), hidden_size=width, intermediate_size=mlp,
                     num_hidden_layers=cfg.num_layers, num_attention_heads=cfg.num_heads,
                     num_key_value_heads=cfg.num_kv_heads, head_dim=cfg.head_dim, max_position_embeddings=1024,
                     hidden_activation="gelu_pytorch_tanh", pad_token_id=0, bos_token_id=None,
                     eos_token_id=None)
    model = GemmaModel(gc)
    if vocab == 0:
        model.embed_tokens = None  # goal/action experts take continuous inputs only
    return model


@dataclass
class PrefixCache:
    """Per layer (K, V) of the prefix [B, KV, Tp, hd], its padding mask/ar, and the completion logit."""

    kv: list[tuple[torch.Tensor, torch.Tensor]]
    pad: torch.Tensor
    ar: torch.Tensor
    completion_logit: torch.Tensor


@dataclass
class FusedLayer:
    """One expert layer's weights for inference: Q/K/V in one matrix, gate/up in one, the norms' (1 + w).

    At batch 1 a forward pass is bound by the number of kernel calls, not by arithmetic: one matmul for
    Q, K and V instead of three gives the same numbers (the rows of the product do not interact)."""

    norm_in: torch.Tensor
    qkv: torch.Tensor
    o: torch.Tensor
    norm_post: torch.Tensor
    gate_up: torch.Tensor
    down: torch.Tensor
    eps: float

    @classmethod
    def of(cls, layer: nn.Module) -> FusedLayer:
        att, mlp = layer.self_attn, layer.mlp
        return cls(norm_in=1.0 + layer.input_layernorm.weight.detach().float(),
                   qkv=torch.cat([att.q_proj.weight, att.k_proj.weight, att.v_proj.weight]).detach(),
                   o=att.o_proj.weight.detach(),
                   norm_post=1.0 + layer.post_attention_layernorm.weight.detach().float(),
                   gate_up=torch.cat([mlp.gate_proj.weight, mlp.up_proj.weight]).detach(),
                   down=mlp.down_proj.weight.detach(), eps=layer.input_layernorm.eps)


def _rms_norm(x: torch.Tensor, scale: torch.Tensor, eps: float) -> torch.Tensor:
    """GemmaRMSNorm with its (1 + weight) precomputed: the same operations in the same order."""
    y = x.float()
    return (y * torch.rsqrt(y.pow(2).mean(-1, keepdim=True) + eps) * scale).type_as(x)


# ----------------------------------------------------------------------------- the policy network
class GuidedVLA(nn.Module):
    def __init__(self, cfg: VlaConfig, derived: VlaDerived):
        super().__init__()
        self.cfg, self.derived = cfg, derived
        if (cfg.uses_goal or cfg.image_tokenizer == "phi") and (derived.goal_dim <= 0 or derived.goal_tokens <= 0):
            raise HwmError(f"the {cfg.variant} variant with image_tokenizer={cfg.image_tokenizer!r} needs goal_dim and "
                           "goal_tokens (the frozen encoder's token shape)")
        wu, wg, wa = cfg.width_understanding, cfg.width_goal, cfg.width_action
        self.understanding = _gemma(cfg, wu, cfg.mlp_understanding, len(derived.vocab))
        self.goal = _gemma(cfg, wg, cfg.mlp_goal, 0) if cfg.uses_goal else None
        self.action = _gemma(cfg, wa, cfg.mlp_action, 0)
        self.rotary = self.understanding.rotary_emb
        if cfg.backbone == "paligemma":
            self._load_paligemma(cfg.pretrained_path)
        # Understanding inputs
        self.cls = nn.Parameter(torch.randn(1, 1, wu) * 0.02)
        if cfg.image_tokenizer == "conv":
            self.image_tok = nn.ModuleList(ConvTokenizer(cfg, wu) for _ in cfg.cameras)
            self.n_img = self.image_tok[0].num_tokens
        else:  # frozen phi tokens, projected (the encoder runs outside, so it can be cached)
            self.image_proj = nn.ModuleList(nn.Linear(derived.goal_dim, wu) for _ in cfg.cameras)
            self.n_img = min(derived.goal_tokens, cfg.goal_pool)
            self.image_pos = nn.Parameter(torch.randn(len(cfg.cameras), self.n_img, wu) * 0.02)
        self.state_proj = nn.Linear(cfg.state_input_dim, wu)
        # Goal inputs
        if cfg.uses_goal:
            self.n_goal = min(derived.goal_tokens, cfg.goal_pool)
            self.goal_proj = nn.Linear(derived.goal_dim, wg)
            self.goal_pos = nn.Parameter(torch.randn(self.n_goal, wg) * 0.02)
        # Action inputs/outputs (time by concatenation)
        self.action_in = nn.Linear(cfg.action_dim, wa)
        self.action_time_in = nn.Linear(2 * wa, wa)
        self.action_time_out = nn.Linear(wa, wa)
        self.action_out = nn.Linear(wa, cfg.action_dim)
        self.completion_head = nn.Sequential(nn.Linear(wu, wu), nn.SiLU(), nn.Linear(wu, 1))
        self.grounding_head = nn.Sequential(nn.Linear(wu, wu), nn.SiLU(), nn.Linear(wu, 3))
        self._fused: list[list[FusedLayer] | None] | None = None  # prepare_inference()
        self._compiled: dict[str, Any] | None = None  # compile_inference()

    def prepare_inference(self) -> GuidedVLA:
        """Eval mode, no gradients, and fused per-layer weights that the forward passes use from now on (same
        outputs, fewer kernel calls). ``train()`` or loading other weights drops them."""
        self.eval().requires_grad_(False)
        self._fused = [None if e is None else [FusedLayer.of(layer) for layer in e.layers]
                       for e in (self.understanding, self.goal, self.action)]
        return self

    def compile_inference(self, backend: str = "inductor") -> GuidedVLA:
        """``torch.compile`` the three inference passes (prefix, one Euler step, completion head) over the fused
        weights: at batch 1 on a CPU the cost is the number of kernel calls, and inductor fuses the elementwise
        ones (measured 1.5x per pass, `python benchmarks/run.py vla`). Each new input shape compiles once per
        process (seconds; inductor keeps its cache on disk for the next process). The outputs differ from the
        eager passes in the last bits (another summation order), as with another thread count. ``backend``: a
        ``torch.compile`` backend (tests use "aot_eager", which traces the same graphs and generates no C++)."""
        import shutil

        if backend == "inductor" and not shutil.which(os.environ.get("CXX", "g++")):
            raise HwmError("compile=true needs a C++ compiler for torch's CPU kernels (g++: `apt install g++`, or "
                           "set CXX); leave compile=false to run the policy eagerly")
        if self._fused is None:
            self.prepare_inference()
        self._compiled = {name: torch.compile(getattr(self, "_" + name), dynamic=False, backend=backend)
                          for name in ("encode_prefix", "velocity_cached", "completion_logit")}
        return self

    def train(self, mode: bool = True) -> GuidedVLA:
        if mode:
            self._fused = self._compiled = None
        return super().train(mode)

    def load_state_dict(self, *args, **kwargs):
        self._fused = self._compiled = None  # they would hold the old weights
        return super().load_state_dict(*args, **kwargs)

    def _load_paligemma(self, path: str | None) -> None:
        """Initialise the understanding expert from a local PaliGemma checkpoint (no downloads)."""
        from transformers import PaliGemmaForConditionalGeneration

        pg = PaliGemmaForConditionalGeneration.from_pretrained(path, local_files_only=True)
        lm = pg.model.language_model.state_dict()
        own = self.understanding.state_dict()
        bad = [k for k in own if k not in lm or lm[k].shape != own[k].shape]
        if bad:
            raise HwmError(f"{path}: PaliGemma language model does not fit the understanding expert: {bad[:5]}")
        self.understanding.load_state_dict({k: lm[k] for k in own})

    @property
    def experts(self) -> list[GemmaModel]:
        return [e for e in (self.understanding, self.goal, self.action) if e is not None]

    @property
    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    # ------------------------------------------------------------------ embeddings
    def _target_geometry(self, batch: dict) -> torch.Tensor:
        """The triangulated target (geometry_vla) from the keypoints the image tokenizers just computed."""
        from hwm.models.vla.geometry_vla import target_features

        if self.derived.camera_geometry is None:
            raise HwmError("triangulate_target needs the camera geometry in the checkpoint (set when training starts)")
        if "pose" not in batch:
            raise HwmError("triangulate_target needs the raw TCP pose (x, y, z, yaw) in the batch as 'pose'")
        # Detached: keypoint 0 stays what the grounding loss makes it, the object's image position.
        return target_features(self.derived.camera_geometry, list(self.cfg.cameras), self.target_keypoints().detach(),
                               batch["pose"].float(), self.cfg.grounding_scale)

    def target_keypoints(self) -> torch.Tensor:
        """Keypoint 0 of each camera's tokenizer from its last forward pass, [B, C, 2] in [-1, 1]."""
        return torch.stack([tok.last_keypoints[:, 0] for tok in self.image_tok], 1)

    def embed_understanding(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """[CLS] + image tokens per camera + q + text -> (tokens [B, Tu, Wu], pad [B, Tu])."""
        cfg = self.cfg
        b = batch["state"].shape[0]
        emb = self.understanding.embed_tokens(batch["text_ids"])  # scaled by sqrt(width), as in Gemma
        parts = [self.cls.expand(b, -1, -1)]
        if cfg.image_tokenizer == "conv":
            imgs = batch["images"]  # [B, C, 3, S, S] in [0, 1]
            if imgs.shape[1] != len(cfg.cameras) or imgs.shape[-1] != cfg.image_size:
                raise HwmError(f"images must be [B, {len(cfg.cameras)}, 3, {cfg.image_size}, {cfg.image_size}], "
                               f"got {list(imgs.shape)}")
            summary = None
            if cfg.film_text:  # mean of the instruction's word embeddings, unit scale
                m = batch["text_mask"].to(emb.dtype)[..., None]
                summary = F.layer_norm((emb * m).sum(1) / m.sum(1).clamp(min=1), emb.shape[-1:])
            parts += [tok(imgs[:, i], summary) for i, tok in enumerate(self.image_tok)]
        else:
            toks = batch["image_tokens"]  # [B, C, N, D]
            parts += [self.image_proj[i](pool_tokens(toks[:, i], cfg.goal_pool)) + self.image_pos[i]
                      for i in range(len(cfg.cameras))]
        state = batch["state"]
        if cfg.triangulate_target:
            state = torch.cat([state, self._target_geometry(batch)], -1)
        parts.append(self.state_proj(state)[:, None])
        parts.append(emb)
        tokens = torch.cat(parts, 1)
        pad = torch.ones(tokens.shape[:2], dtype=torch.bool, device=tokens.device)
        pad[:, -emb.shape[1]:] = batch["text_mask"]
        return tokens, pad

    def embed_goal(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        g = batch.get("goal_tokens")
        if g is None:
            raise HwmError("the hwm variant needs goal_tokens (phi features of the subgoal) in its input")
        if g.shape[-1] != self.derived.goal_dim:
            raise HwmError(f"goal tokens have dimension {g.shape[-1]}, this policy was trained on "
                           f"{self.derived.goal_dim}")
        tokens = self.goal_proj(pool_tokens(g, self.cfg.goal_pool)) + self.goal_pos
        return tokens, torch.ones(tokens.shape[:2], dtype=torch.bool, device=tokens.device)

    def embed_action(self, x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        a = self.action_in(x_t)
        te = sincos_time(t, a.shape[-1])[:, None].expand_as(a)
        return self.action_time_out(F.silu(self.action_time_in(torch.cat([a, te], -1))))

    # ------------------------------------------------------------------ the shared-attention transformer
    def _layer(self, i: int, hiddens: list[torch.Tensor | None], experts: list[GemmaModel], cos: torch.Tensor,
               sin: torch.Tensor, mask: torch.Tensor, past: tuple[torch.Tensor, torch.Tensor] | None
               ) -> tuple[list[torch.Tensor | None], tuple[torch.Tensor, torch.Tensor]]:
        cfg = self.cfg
        fused = self._fused if self._fused is not None and not torch.is_grad_enabled() else None
        nq, nkv = cfg.num_heads * cfg.head_dim, cfg.num_kv_heads * cfg.head_dim
        qs, ks, vs, lens = [], [], [], []
        for j, (h, e) in enumerate(zip(hiddens, experts, strict=True)):
            if h is None:
                lens.append(0)
                continue
            b, t, _ = h.shape
            if fused is not None:
                f = fused[j][i]
                q, k, v = F.linear(_rms_norm(h, f.norm_in, f.eps), f.qkv).split([nq, nkv, nkv], -1)
            else:
                layer = e.layers[i]
                x = layer.input_layernorm(h)
                att = layer.self_attn
                q, k, v = att.q_proj(x), att.k_proj(x), att.v_proj(x)
            qs.append(q.view(b, t, cfg.num_heads, cfg.head_dim).transpose(1, 2))
            ks.append(k.view(b, t, cfg.num_kv_heads, cfg.head_dim).transpose(1, 2))
            vs.append(v.view(b, t, cfg.num_kv_heads, cfg.head_dim).transpose(1, 2))
            lens.append(t)
        q, k, v = torch.cat(qs, 2), torch.cat(ks, 2), torch.cat(vs, 2)
        q, k = apply_rotary_pos_emb(q, k, cos, sin)
        if past is not None:
            k, v = torch.cat([past[0], k], 2), torch.cat([past[1], v], 2)
        kv = (k, v)
        rep = cfg.num_heads // cfg.num_kv_heads
        if rep > 1:
            k, v = k.repeat_interleave(rep, 1), v.repeat_interleave(rep, 1)
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask[:, None])
        out = out.transpose(1, 2).reshape(q.shape[0], q.shape[2], cfg.num_heads * cfg.head_dim)
        new, start = [], 0
        for j, (h, e, n) in enumerate(zip(hiddens, experts, lens, strict=True)):
            if h is None:
                new.append(None)
                continue
            if fused is not None:
                f = fused[j][i]
                h = h + F.linear(out[:, start:start + n], f.o)
                gate, up = F.linear(_rms_norm(h, f.norm_post, f.eps), f.gate_up).chunk(2, -1)
                h = h + F.linear(e.layers[i].mlp.act_fn(gate) * up, f.down)
            else:
                layer = e.layers[i]
                h = h + layer.self_attn.o_proj(out[:, start:start + n])
                h = h + layer.mlp(layer.post_attention_layernorm(h))
            new.append(h)
            start += n
        return new, kv

    def attention_inputs(self, pad: torch.Tensor, ar: torch.Tensor, past: PrefixCache | None, ref: torch.Tensor
                         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(mask, cos, sin) of a token block (a suffix of ``past`` when given); ``ref`` gives dtype and device.
        They depend on the layout only, so the Euler steps of one chunk share them."""
        if past is not None:
            full_pad, full_ar = torch.cat([past.pad, pad], 1), torch.cat([past.ar, ar], 1)
        else:
            full_pad, full_ar = pad, ar
        mask = make_att_2d_masks(full_pad, full_ar)[:, -pad.shape[1]:]
        pos = (torch.cumsum(full_pad.long(), 1) - 1).clamp(min=0)[:, -pad.shape[1]:]
        cos, sin = self.rotary(ref, pos)
        return mask, cos, sin

    def run(self, hiddens: list[torch.Tensor | None], pad: torch.Tensor, ar: torch.Tensor,
            past: PrefixCache | None = None, inputs: tuple[torch.Tensor, ...] | None = None
            ) -> tuple[list[torch.Tensor | None], list[tuple]]:
        """Run all layers over the given experts' tokens (None = absent). With ``past``, the tokens are
        a suffix that also attends to the cached prefix; returns normed outputs and per-layer (K, V).
        ``inputs``: :meth:`attention_inputs` of this layout, when the caller has them already."""
        experts = [self.understanding, self.goal, self.action]
        ref = next(h for h in hiddens if h is not None)
        mask, cos, sin = inputs if inputs is not None else self.attention_inputs(pad, ar, past, ref)
        kvs = []
        for i in range(self.cfg.num_layers):
            hiddens, kv = self._layer(i, hiddens, experts, cos, sin, mask, past.kv[i] if past else None)
            kvs.append(kv)
        outs = [None if h is None else e.norm(h) for h, e in zip(hiddens, experts, strict=True)]
        return outs, kvs

    # ------------------------------------------------------------------ training
    def prefix(self, batch: dict) -> tuple[list[torch.Tensor | None], torch.Tensor, torch.Tensor]:
        """Prefix tokens (understanding, goal), their padding and ar."""
        u, pu = self.embed_understanding(batch)
        b = u.shape[0]
        hiddens: list[torch.Tensor | None] = [u, None, None]
        pads, lens, starts = [pu], [u.shape[1]], [False]
        if self.cfg.uses_goal:
            g, pg = self.embed_goal(batch)
            hiddens[1] = g
            pads.append(pg)
            lens.append(g.shape[1])
            starts.append(True)
        ar = block_ar(lens, starts, b, u.device)
        return hiddens, torch.cat(pads, 1), ar

    def forward_all(self, batch: dict, x_t: torch.Tensor, t: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor | None]]:
        """One pass over prefix + action tokens (training, or sampling without the cache).
        Returns (velocity [B, k, A], completion logit [B], expert outputs)."""
        hiddens, pad, ar = self.prefix(batch)
        a = self.embed_action(x_t, t)
        hiddens[2] = a
        b, k = a.shape[:2]
        pad = torch.cat([pad, torch.ones(b, k, dtype=torch.bool, device=a.device)], 1)
        ar = torch.cat([ar, block_ar([k], [True], b, a.device)], 1)
        outs, _ = self.run(hiddens, pad, ar)
        return self.action_out(outs[2]), self.completion_head(outs[0][:, 0]).squeeze(-1), outs

    def loss(self, batch: dict, completion_weight: float = 0.5, grounding_weight: float = 1.0,
             generator: torch.Generator | None = None) -> tuple[torch.Tensor, dict]:
        """Flow loss + completion_weight * completion BCE + grounding_weight * the grounding losses (the target's
        offset from [CLS]; keypoint 0 heatmaps where the batch has the target's image positions)."""
        actions = batch["actions"]
        noise = torch.randn(actions.shape, generator=generator, device=actions.device)
        t = sample_time(actions.shape[0], generator, actions.device)
        x_t, u = noisy_input(actions, noise, t)
        v, logit, outs = self.forward_all(batch, x_t, t)
        fl = flow_loss(v, u, ~batch["action_is_pad"])
        done = batch["done"].float()
        bce = F.binary_cross_entropy_with_logits(logit, done)
        with torch.no_grad():
            pred = logit > 0
            acc = (pred == done.bool()).float().mean()
        total = fl + completion_weight * bce
        metrics = {"flow": fl.detach(), "bce": bce.detach(), "done_acc": acc}
        if grounding_weight > 0:
            target = batch.get("target")
            if target is None:
                raise HwmError("grounding_weight > 0 needs the target position in the batch (dataset column "
                               "logic.target_position; regenerate the data, or set grounding_weight=0)")
            pos = self.grounding_head(outs[0][:, 0])
            total = total + grounding_weight * F.smooth_l1_loss(pos, target)
            with torch.no_grad():  # mean error in cm, the figure that says whether the object was found
                metrics["ground_cm"] = (pos - target).norm(dim=-1).mean() * self.cfg.grounding_scale * 100
            px = batch.get("target_px")  # [B, C, 2]
            if px is not None and self.cfg.image_tokenizer == "conv":
                # Dense supervision: keypoint 0 of each camera is a heatmap over its feature cells, trained
                # (cross-entropy) towards the bilinear split of the named object's image position over
                # the four nearest cell centres, so its expected position is the object's, not a cell's.
                ce_sum, d_sum, n_seen = 0.0, 0.0, 0.0
                for c, tok in enumerate(self.image_tok):
                    logits = tok.last_keypoint_logits[:, 0]  # [B, h*w]
                    seen = (px[:, c].abs() < 1).all(-1).float()
                    soft = heatmap_target(px[:, c], math.isqrt(logits.shape[-1]))
                    ce = -(soft * logits.log_softmax(-1)).sum(-1)
                    ce_sum = ce_sum + (ce * seen).sum()
                    with torch.no_grad():  # distance of the expected keypoint, pixels of the policy's image
                        d_sum = d_sum + ((tok.last_keypoints[:, 0] - px[:, c]).norm(dim=-1) * seen).sum()
                    n_seen = n_seen + seen.sum()
                n_seen = torch.as_tensor(n_seen).clamp(min=1)
                total = total + grounding_weight * ce_sum / n_seen
                metrics["kp_px"] = d_sum / n_seen * self.cfg.image_size / 2
        return total, metrics

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def encode_prefix(self, batch: dict) -> PrefixCache:
        """The prefix's per-layer K/V, its layout and the completion logit, for the Euler steps of one chunk."""
        if self._compiled is not None:
            return self._compiled["encode_prefix"](batch)
        return self._encode_prefix(batch)

    def _encode_prefix(self, batch: dict) -> PrefixCache:
        hiddens, pad, ar = self.prefix(batch)
        outs, kvs = self.run(hiddens, pad, ar)
        return PrefixCache(kvs, pad, ar, self.completion_head(outs[0][:, 0]).squeeze(-1))

    @torch.no_grad()
    def velocity_cached(self, cache: PrefixCache, x_t: torch.Tensor, t: torch.Tensor,
                        inputs: tuple[torch.Tensor, ...] | None = None) -> torch.Tensor:
        """The flow's velocity at (x_t, t) for the cached prefix; ``inputs``: the action block's
        :meth:`attention_inputs`, the same for every Euler step of a chunk."""
        if self._compiled is not None:
            return self._compiled["velocity_cached"](cache, x_t, t, inputs)
        return self._velocity_cached(cache, x_t, t, inputs)

    def _velocity_cached(self, cache: PrefixCache, x_t: torch.Tensor, t: torch.Tensor,
                         inputs: tuple[torch.Tensor, ...] | None = None) -> torch.Tensor:
        a = self.embed_action(x_t, t)
        b, k = a.shape[:2]
        pad = torch.ones(b, k, dtype=torch.bool, device=a.device)
        outs, _ = self.run([None, None, a], pad, block_ar([k], [True], b, a.device), past=cache, inputs=inputs)
        return self.action_out(outs[2])

    @torch.no_grad()
    def sample_actions(self, batch: dict, noise: torch.Tensor | None = None, steps: int = 10,
                       use_cache: bool = True, generator: torch.Generator | None = None
                       ) -> tuple[torch.Tensor, torch.Tensor]:
        """Euler-integrate the flow from noise (t=1) to actions (t=0) in ``steps`` steps: (chunk [B, k, A],
        completion logit [B]). With ``use_cache`` the prefix runs once; otherwise every step recomputes it (for
        the benchmark)."""
        cfg = self.cfg
        b = batch["state"].shape[0]
        x = noise if noise is not None else torch.randn(b, cfg.chunk_size, cfg.action_dim, generator=generator,
                                                        device=batch["state"].device)
        if x.shape != (b, cfg.chunk_size, cfg.action_dim):
            raise HwmError(f"noise must be [{b}, {cfg.chunk_size}, {cfg.action_dim}], got {list(x.shape)}")
        dt = -1.0 / steps
        if use_cache:
            cache = self.encode_prefix(batch)
            logit = cache.completion_logit
            pad = torch.ones(b, cfg.chunk_size, dtype=torch.bool, device=x.device)
            inputs = self.attention_inputs(pad, block_ar([cfg.chunk_size], [True], b, x.device), cache, x)
            for s in range(steps):
                t = torch.full((b,), 1.0 + s * dt, device=x.device)
                x = x + dt * self.velocity_cached(cache, x, t, inputs)
        else:
            for s in range(steps):
                t = torch.full((b,), 1.0 + s * dt, device=x.device)
                v, logit, _ = self.forward_all(batch, x, t)
                x = x + dt * v
        return x, logit

    @torch.no_grad()
    def locate_target(self, batch: dict) -> torch.Tensor:
        """The grounding head's estimate of the target's offset from the gripper, metres [B, 3]."""
        u, pu = self.embed_understanding(batch)
        outs, _ = self.run([u, None, None], pu, torch.zeros_like(pu))
        return self.grounding_head(outs[0][:, 0]) * self.cfg.grounding_scale

    @torch.no_grad()
    def completion_logit(self, batch: dict) -> torch.Tensor:
        """Only the understanding expert runs: [CLS] never attends to goal or action tokens."""
        if self._compiled is not None:
            return self._compiled["completion_logit"](batch)
        return self._completion_logit(batch)

    def _completion_logit(self, batch: dict) -> torch.Tensor:
        u, pu = self.embed_understanding(batch)
        ar = torch.zeros_like(pu)
        outs, _ = self.run([u, None, None], pu, ar)
        return self.completion_head(outs[0][:, 0]).squeeze(-1)
