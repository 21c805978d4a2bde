"""The tiny logical state estimator: a small classifier on frozen φ tokens (+ q) over candidate atoms.

Each candidate atom is a query built compositionally from its symbols (predicate + argument embeddings by
position), so that an atom rarely true in training, e.g. ``(in chocolate_pudding_1 drawer_1)`` in a LoHo
state, shares what the model knows about the pudding, the drawer and ``in``. The queries cross-attend to a
small transformer over the image tokens of both cameras and q; one logit per atom. Only a scene's
candidates are scored (the rest are masked out of the loss), so the same model serves every scene.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from hwm.models.common.legacy import legacy_converter
from hwm.models.io import CheckpointError, load_parts, load_weights, save_parts, save_weights, weights_metadata
from hwm.models.state.atoms import global_atoms, structured_decode
from hwm.models.state.configuration_state import CLASSES, DERIVED, REMOVED, StateConfig, StateTrainingConfig
from hwm.models.vwm.text_vwm import WORD, SymbolTokenizer

_LEGACY = legacy_converter(CLASSES, DERIVED, REMOVED)


@dataclass
class StateEstimate:
    atoms: list[str]  # the estimated logical state (canonical atoms, sorted)
    probs: dict[str, float]  # per candidate atom

    @property
    def text(self) -> str:
        return " ".join(self.atoms) if self.atoms else "(none)"


class StateClassifier(nn.Module):
    """``feature_tokens`` x ``feature_dim``: the φ tokens per camera it reads (from the feature cache);
    ``training`` is kept so that a saved model records how it was trained."""

    def __init__(self, cfg: StateConfig, *, feature_dim: int, feature_tokens: int,
                 training: StateTrainingConfig | None = None):
        super().__init__()
        self.cfg = cfg
        self.feature_dim, self.feature_tokens = feature_dim, feature_tokens
        self.training_cfg = training or StateTrainingConfig()
        self.tokenizer = SymbolTokenizer(cfg.symbols)
        self.atoms = list(global_atoms(cfg.symbols))
        self.atom_index = {a: i for i, a in enumerate(self.atoms)}
        h = cfg.hidden_size
        self.in_proj = nn.Linear(feature_dim, h)
        self.pos = nn.Parameter(torch.randn(len(cfg.cameras), feature_tokens, h) * 0.02)
        self.q_proj = nn.Linear(cfg.state_dim, h)
        layer = nn.TransformerEncoderLayer(h, cfg.num_heads, 2 * h, cfg.dropout, batch_first=True, norm_first=True)
        self.body = nn.TransformerEncoder(layer, cfg.num_layers, enable_nested_tensor=False)
        self.sym = nn.Embedding(len(self.tokenizer), h)
        self.arg_pos = nn.Parameter(torch.randn(3, h) * 0.02)
        self.cross = nn.MultiheadAttention(h, cfg.num_heads, dropout=cfg.dropout, batch_first=True)
        self.norm = nn.LayerNorm(h)
        self.out = nn.Sequential(nn.Linear(2 * h, h), nn.GELU(), nn.Linear(h, 1))
        ids = torch.zeros(len(self.atoms), 3, dtype=torch.long)
        for i, a in enumerate(self.atoms):
            words = [w for w in WORD.findall(a) if w not in "()"]
            for j, w in enumerate(words[:3]):
                ids[i, j] = self.tokenizer.ids.get(w, self.tokenizer.unk_id)
        self.register_buffer("atom_ids", ids, persistent=False)
        for name, size in (("feat_mean", feature_dim), ("feat_std", feature_dim),
                           ("q_mean", cfg.state_dim), ("q_std", cfg.state_dim)):
            self.register_buffer(name, torch.zeros(size) if "mean" in name else torch.ones(size))

    def set_stats(self, feat_mean, feat_std, q_mean, q_std) -> None:
        for name, v in (("feat_mean", feat_mean), ("feat_std", feat_std), ("q_mean", q_mean), ("q_std", q_std)):
            getattr(self, name).copy_(torch.as_tensor(v, dtype=torch.float32))

    def atom_queries(self) -> torch.Tensor:
        e = self.sym(self.atom_ids)  # (A, 3, h); pad id 0 for missing arguments, masked below
        present = (self.atom_ids != self.tokenizer.pad_id).float().unsqueeze(-1)
        return ((e + self.arg_pos[None]) * present).sum(1)

    def forward(self, obs: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """obs (B, C, N, D) raw φ tokens, q (B, S) raw -> logits (B, A) over :func:`global_atoms`."""
        b = obs.shape[0]
        z = (obs - self.feat_mean) / self.feat_std
        x = self.in_proj(z) + self.pos[None]
        x = torch.cat([x.flatten(1, 2), self.q_proj((q - self.q_mean) / self.q_std)[:, None]], dim=1)
        mem = self.body(x)
        qa = self.atom_queries()[None].expand(b, -1, -1)
        att, _ = self.cross(self.norm(qa), mem, mem, need_weights=False)
        return self.out(torch.cat([qa, att], dim=-1)).squeeze(-1)

    def candidate_mask(self, candidates: Sequence[str]) -> torch.Tensor:
        unknown = [c for c in candidates if c not in self.atom_index]
        if unknown:
            raise ValueError(f"atoms outside this estimator's label space: {unknown[:5]}")
        m = torch.zeros(len(self.atoms), dtype=torch.bool)
        m[[self.atom_index[c] for c in candidates]] = True
        return m

    @torch.no_grad()
    def estimate_tokens(self, obs_tokens: dict[str, torch.Tensor], q, candidates: Sequence[str],
                        structured: bool = True) -> StateEstimate:
        """From φ tokens per camera ((N, D) each) and q -> the estimated state over ``candidates``."""
        missing = [c for c in self.cfg.cameras if c not in obs_tokens]
        if missing:
            raise ValueError(f"obs_tokens lacks camera(s) {missing}")
        obs = torch.stack([obs_tokens[c].float() for c in self.cfg.cameras])[None]
        p = torch.sigmoid(self(obs, torch.as_tensor(q, dtype=torch.float32).reshape(1, -1)))[0]
        probs = {c: float(p[self.atom_index[c]]) for c in candidates}
        atoms = structured_decode(probs, candidates) if structured else sorted(c for c in candidates if probs[c] >= 0.5)
        return StateEstimate(atoms, probs)

    def save(self, folder: str | Path) -> Path:
        folder = Path(folder)
        save_parts(folder, self.cfg.type, {"model": self.cfg, "training": self.training_cfg},
                   {"feature_dim": self.feature_dim, "feature_tokens": self.feature_tokens})
        save_weights(folder, self, metadata={"atoms": " ".join(self.atoms)})
        return folder

    @classmethod
    def load(cls, folder: str | Path) -> StateClassifier:
        folder = Path(folder)
        if not folder.exists():
            raise CheckpointError(f"no state estimator at {folder} (train one with `hwm train state`)")
        if not (folder / "config.json").is_file() and (folder / "model/config.json").is_file():
            folder = folder / "model"
        parts, derived = load_parts(folder, StateConfig.type, CLASSES, legacy=_LEGACY)
        missing = [k for k in DERIVED if k not in derived]
        if missing:
            raise CheckpointError(f"{folder}/config.json: derived lacks {missing}")
        model = cls(parts["model"], feature_dim=int(derived["feature_dim"]),
                    feature_tokens=int(derived["feature_tokens"]), training=parts["training"])
        saved = weights_metadata(folder).get("atoms", "")
        if saved and saved != " ".join(model.atoms):
            raise CheckpointError(f"{folder}: saved with another atom vocabulary than this hwm's task suite")
        load_weights(folder, model)
        return model.eval()


class StateEstimator:
    """The run-time interface: images (+ q) -> logical state over a scene's candidate atoms.

    ``tiny``: φ (frozen encoder) + :class:`StateClassifier`; ``vlm``: :class:`~hwm.models.state.vlm_state.
    VlmStateEstimator`. Both have ``estimate(images, q, candidates) -> StateEstimate``.
    """

    def __init__(self, classifier: StateClassifier, encoder):
        self.classifier, self.encoder = classifier, encoder

    @classmethod
    def load(cls, folder: str | Path, encoder_path: str | Path | None = None) -> StateEstimator:
        from hwm.models.encoder import load_frozen_encoder

        clf = StateClassifier.load(folder)
        encoder_path = encoder_path or clf.cfg.encoder_path
        if not encoder_path:
            raise CheckpointError(f"{folder}: the state estimator needs its frozen encoder φ: pass its folder")
        return cls(clf, load_frozen_encoder(encoder_path))

    @torch.no_grad()
    def estimate(self, images: dict[str, object], q, candidates: Sequence[str]) -> StateEstimate:
        """images: camera key -> HWC uint8 array (as the env returns) or CHW tensor."""
        toks = {}
        for cam in self.classifier.cfg.cameras:
            if cam not in images:
                raise ValueError(f"images lacks camera {cam!r}")
            img = torch.as_tensor(images[cam])
            toks[cam] = self.encoder.encode(img[None]).tokens[0]
        return self.classifier.estimate_tokens(toks, q, candidates)
