"""The visual world model: f_pred^{m+1} = VWM(obs_m, a_{m+1}, X_{m+1}, q_m), by flow matching in φ space.

Two experts with separate weights share one attention per layer (openpi's mixture-of-experts layout, see
docs/architecture.md), both built from ``transformers`` ``GemmaConfig`` decoder layers:

* the **understanding expert** reads the prefix: obs_m's φ tokens of both cameras (pooled 2x2 at tiny
  scale), the canonical text of a_{m+1} and X_{m+1} (symbol tokens), and q_m; bidirectional inside itself;
* the **prediction expert** reads the suffix: the noisy goal tokens x_t (plus obs_m's goal-camera token at
  the same patch and the flow time); it attends to the prefix and to itself. With openpi's ar-flag mask
  (prefix all 0, suffix starts with 1) the prefix never sees the suffix, so running the prefix once and
  the suffix against its cached keys/values is exactly the joint attention; we do that in training too.

A **prediction head** (two linear layers, widening x2 then back to the feature size, as in the paper) maps
the suffix to the velocity. Sampling: Euler from noise (t=1) to t=0 (hwm.models.common.flow); the prefix
keys/values are computed once per query.

Everything is in standardized φ space (per-dimension mean/std of the training features, stored as buffers
with the weights). The flow produces the (scaled) change z_goal - z_obs of the goal camera's tokens: most of
the scene does not move during one subtask.

A grounding head on the q token regresses where a_{m+1}'s first argument is relative to the gripper, and a
locate head picks the goal camera's pooled obs token that holds it; the locate map (the *target hint*) is
added to each prediction-expert token as p(cell) x a learned vector, so the tokens where the subgoal must
change know it.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from hwm.errors import HwmError
from hwm.models.common.flow import euler_sample, noisy_input, sample_time
from hwm.models.common.legacy import legacy_converter
from hwm.models.common.swd import sliced_wasserstein
from hwm.models.io import CheckpointError, load_parts, load_weights, save_parts, save_weights
from hwm.models.vwm.configuration_vwm import (
    ABSENT,
    CLASSES,
    DERIVED,
    REMOVED,
    VwmConfig,
    VwmInferenceConfig,
    VwmTrainingConfig,
)
from hwm.models.vwm.text_vwm import SymbolTokenizer

_LEGACY = legacy_converter(CLASSES, DERIVED, REMOVED, ABSENT)


def gemma_config(hidden: int, intermediate: int, cfg: VwmConfig, vocab: int):
    from transformers import GemmaConfig

    return GemmaConfig(vocab_size=max(vocab, 2), hidden_size=hidden, intermediate_size=intermediate,
                       num_hidden_layers=cfg.num_layers, num_attention_heads=cfg.num_heads,
                       num_key_value_heads=cfg.num_kv_heads, head_dim=cfg.head_dim, max_position_embeddings=1024,
                       hidden_activation="gelu_pytorch_tanh", pad_token_id=0, bos_token_id=0,
                       eos_token_id=1)


def time_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """Sinusoidal embedding of flow times t in [0, 1] (periods 4e-3 .. 4, as in openpi)."""
    half = dim // 2
    frac = torch.linspace(0.0, 1.0, half, device=t.device)
    period = 4e-3 * (4.0 / 4e-3) ** frac
    ang = 2 * math.pi * t[:, None] / period[None]
    return torch.cat([ang.sin(), ang.cos()], dim=-1)


def target_cell(px: torch.Tensor, grid: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Image coordinates (B, 2) in [-1, 1] (x right, y down) -> (row-major cell of a grid x grid
    token map (B,), whether the point is in view (B,) float)."""
    col = ((px[:, 0] + 1) / 2 * grid).floor().clamp(0, grid - 1).long()
    row = ((px[:, 1] + 1) / 2 * grid).floor().clamp(0, grid - 1).long()
    return row * grid + col, (px.abs() < 1).all(-1).float()


class VisualWorldModel(nn.Module):
    """``feature_tokens`` x ``feature_dim``: the φ tokens per camera (from the feature cache); ``training``
    (the loss weights) is kept so that a saved model records how it was trained; ``inference``: how a query
    samples."""

    def __init__(self, cfg: VwmConfig, *, feature_dim: int, feature_tokens: int,
                 training: VwmTrainingConfig | None = None, inference: VwmInferenceConfig | None = None):
        super().__init__()
        from transformers import GemmaModel

        grid = round(feature_tokens ** 0.5)
        if grid * grid != feature_tokens or grid % cfg.obs_pool:
            raise HwmError(f"feature_tokens {feature_tokens} must be a square grid divisible by obs_pool "
                           f"{cfg.obs_pool}")
        self.tokenizer = SymbolTokenizer(cfg.symbols)
        self.cfg = cfg
        self.feature_dim, self.feature_tokens = feature_dim, feature_tokens
        self.training_cfg = training or VwmTrainingConfig()
        self.inference = inference or VwmInferenceConfig()
        vocab = len(self.tokenizer)
        h, hp, d = cfg.hidden_size, cfg.pred_hidden_size, feature_dim
        if cfg.backbone == "pretrained":
            self.und = _pretrained_gemma(cfg)
        else:
            self.und = GemmaModel(gemma_config(h, cfg.intermediate_size, cfg, vocab))
        self.pred = GemmaModel(gemma_config(hp, cfg.pred_intermediate_size, cfg, 2))
        self.pred.embed_tokens = None  # the suffix is continuous; no vocabulary
        self.text_embed = nn.Embedding(vocab, h, padding_idx=self.tokenizer.pad_id)
        n_obs = feature_tokens // cfg.obs_pool ** 2
        self.obs_proj = nn.Linear(d, h)
        self.obs_pos = nn.Parameter(torch.randn(len(cfg.obs_cameras), n_obs, h) * 0.02)
        self.q_proj = nn.Linear(cfg.state_dim, h)
        self.in_proj = nn.Linear(2 * d, hp)  # [x_t, z_obs of the same patch]
        self.goal_pos = nn.Parameter(torch.randn(feature_tokens, hp) * 0.02)
        self.time_mlp = nn.Sequential(nn.Linear(hp, hp), nn.SiLU(), nn.Linear(hp, hp))
        self.head = nn.Sequential(nn.Linear(hp, 2 * hp), nn.GELU(), nn.Linear(2 * hp, d))  # x2 then back
        self.grounding_head = nn.Sequential(nn.Linear(h, h), nn.SiLU(), nn.Linear(h, 3))
        # Dense grounding: which of the goal camera's (pooled) obs tokens holds the named target.
        self.locate_head = nn.Linear(h, 1)
        self.hint_embed = nn.Parameter(torch.randn(hp) * 0.02)
        for name, size in (("feat_mean", d), ("feat_std", d), ("delta_std", d), ("q_mean", cfg.state_dim),
                           ("q_std", cfg.state_dim)):
            self.register_buffer(name, torch.zeros(size) if "mean" in name else torch.ones(size))

    # ------------------------------------------------------------------ normalization
    def set_stats(self, feat_mean, feat_std, delta_std, q_mean, q_std) -> None:
        for name, v in (("feat_mean", feat_mean), ("feat_std", feat_std), ("delta_std", delta_std),
                        ("q_mean", q_mean), ("q_std", q_std)):
            getattr(self, name).copy_(torch.as_tensor(v, dtype=torch.float32).clamp(min=1e-4)
                                      if "std" in name else torch.as_tensor(v, dtype=torch.float32))

    def standardize(self, f: torch.Tensor) -> torch.Tensor:
        return (f - self.feat_mean) / self.feat_std

    def unstandardize(self, z: torch.Tensor) -> torch.Tensor:
        return z * self.feat_std + self.feat_mean

    @property
    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    # ------------------------------------------------------------------ experts
    def _pool(self, z: torch.Tensor) -> torch.Tensor:
        p = self.cfg.obs_pool
        if p == 1:
            return z
        b, n, d = z.shape
        g = round(n ** 0.5)
        grid = z.transpose(1, 2).reshape(b, d, g, g)
        return F.avg_pool2d(grid, p).flatten(2).transpose(1, 2)

    def _layers(self, model, x: torch.Tensor, positions: torch.Tensor, mask: torch.Tensor,
                prefix_kv: list | None = None) -> tuple[torch.Tensor, list]:
        """Run one expert's decoder layers; keys/values of ``prefix_kv`` (if any) are prepended per layer."""
        cos, sin = self.und.rotary_emb(x, positions)
        from transformers.models.gemma.modeling_gemma import apply_rotary_pos_emb

        kvs = []
        b, n, _ = x.shape
        for i, layer in enumerate(model.layers):
            attn = layer.self_attn
            hs = layer.input_layernorm(x)
            q = attn.q_proj(hs).view(b, n, -1, attn.head_dim).transpose(1, 2)
            k = attn.k_proj(hs).view(b, n, -1, attn.head_dim).transpose(1, 2)
            v = attn.v_proj(hs).view(b, n, -1, attn.head_dim).transpose(1, 2)
            q, k = apply_rotary_pos_emb(q, k, cos, sin)
            kvs.append((k, v))
            if prefix_kv is not None:
                k = torch.cat([prefix_kv[i][0], k], dim=2)
                v = torch.cat([prefix_kv[i][1], v], dim=2)
            out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, scale=attn.scaling, enable_gqa=True)
            x = x + attn.o_proj(out.transpose(1, 2).reshape(b, n, -1))
            x = x + layer.mlp(layer.post_attention_layernorm(x))
        return model.norm(x), kvs

    def prefix(self, obs: torch.Tensor, q: torch.Tensor, text_ids: torch.Tensor) -> tuple[list, torch.Tensor]:
        """Understanding expert over (obs φ tokens (B, C, N, D) raw, q (B, S) raw, text ids (B, L)).
        Returns the per-layer keys/values and the key-validity mask (B, L_prefix)."""
        kvs, valid, _ = self._prefix(obs, q, text_ids)
        return kvs, valid

    def locate_logits(self, und_out: torch.Tensor) -> torch.Tensor:
        """The locate head over the goal camera's (pooled) obs tokens of the understanding expert's output:
        (B, n_obs) logits of "this cell holds a_{m+1}'s object"."""
        n_obs = self.feature_tokens // self.cfg.obs_pool ** 2
        gi = self.cfg.obs_cameras.index(self.cfg.goal_camera)
        return self.locate_head(und_out[:, gi * n_obs:(gi + 1) * n_obs]).squeeze(-1)

    def target_hint(self, logits: torch.Tensor) -> torch.Tensor:
        """Locate logits (B, n_obs) -> per goal token probability (B, feature_tokens): each pooled cell's
        softmax probability copied to the pool x pool patches it covers."""
        p, g = self.cfg.obs_pool, round(self.feature_tokens ** 0.5)
        prob = logits.softmax(-1).reshape(-1, 1, g // p, g // p)
        return F.interpolate(prob, scale_factor=p, mode="nearest").flatten(1)

    def _prefix(self, obs: torch.Tensor, q: torch.Tensor, text_ids: torch.Tensor
                ) -> tuple[list, torch.Tensor, torch.Tensor]:
        """As ``prefix``, plus the understanding expert's outputs (B, L_prefix, H): image tokens, q, text."""
        b, c = obs.shape[:2]
        z = self.standardize(obs)
        img = torch.cat([self._pool(z[:, i]) for i in range(c)], dim=1)
        img = self.obs_proj(img) + self.obs_pos.reshape(1, -1, self.obs_pos.shape[-1])
        qn = (q - self.q_mean) / self.q_std
        text = self.text_embed(text_ids)
        x = torch.cat([img, self.q_proj(qn)[:, None], text], dim=1)
        valid = torch.cat([torch.ones(b, img.shape[1] + 1, dtype=torch.bool, device=x.device),
                           text_ids != self.tokenizer.pad_id], dim=1)
        pos = torch.arange(x.shape[1], device=x.device)[None].expand(b, -1)
        out, kvs = self._layers(self.und, x, pos, valid[:, None, None, :])
        return kvs, valid, out

    def velocity(self, x_t: torch.Tensor, t: torch.Tensor, z_obs_goal: torch.Tensor, kvs: list,
                 valid: torch.Tensor, hint: torch.Tensor) -> torch.Tensor:
        """Flow velocity for x_t (B, N, D) at times t (B,); ``hint`` (B, N): the target map (``target_hint``)."""
        b, n, _ = x_t.shape
        h = self.in_proj(torch.cat([x_t, z_obs_goal], dim=-1)) + self.goal_pos[None]
        h = h + hint[..., None] * self.hint_embed
        h = h + self.time_mlp(time_embedding(t, h.shape[-1]))[:, None]
        lp = valid.shape[1]
        pos = (lp + torch.arange(n, device=h.device))[None].expand(b, -1)
        mask = torch.cat([valid, torch.ones(b, n, dtype=torch.bool, device=h.device)], dim=1)[:, None, None, :]
        out, _ = self._layers(self.pred, h, pos, mask, prefix_kv=kvs)
        return self.head(out)

    # ------------------------------------------------------------------ training and sampling
    def _goal_obs(self, obs: torch.Tensor) -> torch.Tensor:
        return obs[:, self.cfg.obs_cameras.index(self.cfg.goal_camera)]

    def _target(self, z_goal: torch.Tensor, z_obs_goal: torch.Tensor) -> torch.Tensor:
        return (z_goal - z_obs_goal) / self.delta_std

    def _from_target(self, x: torch.Tensor, z_obs_goal: torch.Tensor) -> torch.Tensor:
        return z_obs_goal + x * self.delta_std

    def loss(self, batch: dict) -> tuple[torch.Tensor, dict]:
        """w_flow * flow MSE + w_swd * SWD(ẑ_goal, z_goal).

        The flow-matching MSE on the velocity is what makes the iterative denoiser a flow (and keeps each
        predicted token at its patch). The paper's loss, the sliced Wasserstein distance between the predicted
        and target token sets, is applied to the one-step clean estimate x̂_0 = x_t - t·v (mapped back to
        goal tokens): it matches the *distribution* of features (sharp, not averaged), which plain MSE
        blurs. We use both, weight 1 each (measured: docs/vwm.md). The weights are ``training_cfg``'s."""
        cfg, tc = self.cfg, self.training_cfg
        obs, goal = batch["obs"], batch["goal"]
        z_obs_goal = self.standardize(self._goal_obs(obs))
        z_goal = self.standardize(goal)
        x = self._target(z_goal, z_obs_goal)
        noise = torch.randn_like(x)
        t = sample_time(x.shape[0], device=x.device)
        x_t, u = noisy_input(x, noise, t)
        kvs, valid, und_out = self._prefix(obs, batch["q"], batch["text_ids"])
        logits = self.locate_logits(und_out)
        v = self.velocity(x_t, t, z_obs_goal, kvs, valid, self.target_hint(logits))
        # Weight each goal token by how much it changes (its share of the target residual's norm), so the
        # few patches where the gripper and the object go are not drowned by the static background
        # (change_weight 0: plain MSE).
        size = x.norm(dim=-1)
        w = 1 + tc.change_weight * size / size.mean(dim=1, keepdim=True).clamp(min=1e-6)
        l_flow = ((v - u).pow(2).mean(-1) * w).sum() / w.sum()
        x0 = x_t - t[:, None, None] * v
        l_swd = sliced_wasserstein(self._from_target(x0, z_obs_goal), z_goal, tc.swd_projections).mean()
        loss = tc.flow_weight * l_flow + tc.swd_weight * l_swd
        metrics = {"flow": l_flow.detach(), "swd": l_swd.detach()}
        if "target" not in batch and tc.grounding_weight > 0:
            raise ValueError("grounding_weight > 0 needs batch['target'] (dataset column logic.target_position)")
        if "target" in batch:
            n_obs = self.feature_tokens // cfg.obs_pool ** 2
            c = obs.shape[1]
            target = batch["target"] / cfg.grounding_scale
            pos = self.grounding_head(und_out[:, c * n_obs])  # the q token
            loss = loss + tc.grounding_weight * F.smooth_l1_loss(pos, target)
            metrics["ground_cm"] = ((pos - target).norm(dim=-1).mean() * cfg.grounding_scale * 100).detach()
            if "target_px" in batch:
                cell, seen = target_cell(batch["target_px"], round(n_obs ** 0.5))
                ce = F.cross_entropy(logits, cell, reduction="none")
                loss = loss + tc.grounding_weight * (ce * seen).sum() / seen.sum().clamp(min=1)
                hit = (logits.argmax(-1) == cell).float()
                metrics["locate_acc"] = ((hit * seen).sum() / seen.sum().clamp(min=1)).detach()
        return loss, metrics

    @torch.no_grad()
    def predict(self, obs: torch.Tensor, q: torch.Tensor, text_ids: torch.Tensor, steps: int | None = None,
                generator: torch.Generator | None = None) -> torch.Tensor:
        """f_pred (B, N, D) in raw φ space (the space of the encoder's tokens and the feature cache)."""
        kvs, valid, und_out = self._prefix(obs, q, text_ids)
        hint = self.target_hint(self.locate_logits(und_out))
        z_obs_goal = self.standardize(self._goal_obs(obs))
        shape = tuple(z_obs_goal.shape)
        noise = torch.randn(shape, generator=generator).to(obs.device)
        x = euler_sample(lambda x_t, t: self.velocity(x_t, t, z_obs_goal, kvs, valid, hint), shape,
                         steps=steps or self.inference.flow_steps, noise=noise)
        return self.unstandardize(self._from_target(x, z_obs_goal))

    def encode_text(self, actions: list[str], states: list[str]) -> torch.Tensor:
        ids = [self.tokenizer.encode(a, s, self.cfg.max_text_tokens) for a, s in zip(actions, states, strict=True)]
        n = max(len(i) for i in ids)
        return torch.tensor([i + [self.tokenizer.pad_id] * (n - len(i)) for i in ids], dtype=torch.long)

    @torch.no_grad()
    def query(self, obs_tokens: dict[str, torch.Tensor], q: torch.Tensor, action: str, state: str,
              steps: int | None = None, seed: int = 0) -> torch.Tensor:
        """One query at run time: φ tokens per camera ((N, D) each), q_m, the canonical text of a_{m+1} and
        X_{m+1} -> f_pred^{m+1} (N, D)."""
        missing = [c for c in self.cfg.obs_cameras if c not in obs_tokens]
        if missing:
            raise ValueError(f"obs_tokens lacks camera(s) {missing}; needs {self.cfg.obs_cameras}")
        obs = torch.stack([obs_tokens[c].float() for c in self.cfg.obs_cameras])[None]
        q = torch.as_tensor(q, dtype=torch.float32).reshape(1, -1)
        g = torch.Generator().manual_seed(seed)
        return self.predict(obs, q, self.encode_text([action], [state]), steps, generator=g)[0]

    # ------------------------------------------------------------------ io
    def save(self, folder: str | Path) -> Path:
        folder = Path(folder)
        save_parts(folder, self.cfg.type, {"model": self.cfg, "training": self.training_cfg,
                                           "inference": self.inference},
                   {"feature_dim": self.feature_dim, "feature_tokens": self.feature_tokens,
                    "vocab_size": len(self.tokenizer)})
        save_weights(folder, self)
        return folder

    @classmethod
    def load(cls, folder: str | Path) -> VisualWorldModel:
        folder = Path(folder)
        if not folder.exists():
            raise CheckpointError(f"no visual world model at {folder} (train one with `hwm train vwm`)")
        if not (folder / "config.json").is_file() and (folder / "model/config.json").is_file():
            folder = folder / "model"
        parts, derived = load_parts(folder, VwmConfig.type, CLASSES, legacy=_LEGACY)
        missing = [k for k in ("feature_dim", "feature_tokens") if k not in derived]
        if missing:
            raise CheckpointError(f"{folder}/config.json: derived lacks {missing}")
        model = cls(parts["model"], feature_dim=int(derived["feature_dim"]),
                    feature_tokens=int(derived["feature_tokens"]), training=parts["training"],
                    inference=parts["inference"])
        if derived.get("vocab_size", len(model.tokenizer)) != len(model.tokenizer):
            raise CheckpointError(f"{folder}: trained with {derived['vocab_size']} symbols, this hwm has "
                                  f"{len(model.tokenizer)}")
        load_weights(folder, model)
        return model.eval()


def _pretrained_gemma(cfg: VwmConfig):
    """The Gemma language model of a local PaliGemma checkpoint (untested here: no weights on this machine)."""
    path = Path(cfg.pretrained_path or "")
    if not (path / "config.json").is_file():
        raise CheckpointError(f"no PaliGemma checkpoint at {path} (config.json missing); nothing is downloaded")
    from transformers import PaliGemmaForConditionalGeneration

    full = PaliGemmaForConditionalGeneration.from_pretrained(str(path), local_files_only=True)
    lm = full.model.language_model
    c = lm.config
    if (c.num_hidden_layers, c.num_attention_heads, c.head_dim) != (cfg.num_layers, cfg.num_heads, cfg.head_dim):
        raise CheckpointError(f"{path}: Gemma with {c.num_hidden_layers} layers / {c.num_attention_heads} heads / "
                              f"head_dim {c.head_dim} does not match the vwm config")
    return lm
