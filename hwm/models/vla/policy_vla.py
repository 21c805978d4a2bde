"""Serving the guided VLA: a saved policy folder and the per-control-step interface for the runtime.

A policy folder (docs/formats.md)::

    config.json          type "vla", format version 2; sections model (VlaConfig), training
                         (VlaTrainingConfig), inference (VlaInferenceConfig), derived (VlaDerived: vocabulary,
                         camera geometry, the encoder's token shape)
    model.safetensors    EMA weights; metadata: the normalizer fingerprint (and the encoder's, if used)
    normalization.json   the statistics and modes the policy was trained with

Loading checks all three and names the mismatch (missing statistics, statistics that differ from what
the weights were trained with or from the dataset the caller expects, weights that do not fit the config).

Per control step::

    policy = VlaPolicy.load("checkpoints/tiny/vla-logic")
    policy.reset()                                   # new subtask / episode: drop queued actions
    out = policy.step(obs, "(pick butter_1 table)", goal_tokens=f_pred)   # -> StepOutput(action, done_prob)
    action = policy.select_action(obs, text, goal_tokens)                 # the action only
    p = policy.completion_prob(obs, text, goal_tokens)                    # P(a_{m+1} done)

Internally a chunk of k actions is sampled (``num_denoise_steps`` Euler steps over the cached prefix), the
first ``n_action_steps`` are executed, then it re-plans; a change of the conditioning text or goal also
re-plans.
"""

from __future__ import annotations

import dataclasses
import json
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from hwm.data.normalize import Normalizer
from hwm.models.common.legacy import legacy_converter
from hwm.models.io import (
    CheckpointError,
    load_parts,
    load_weights,
    save_parts,
    save_weights,
    weights_metadata,
)
from hwm.models.vla.configuration_vla import (
    DERIVED_FIELDS,
    PART_CLASSES,
    REMOVED_OPTIONS,
    TYPE,
    VlaDerived,
    VlaInferenceConfig,
    VlaTrainingConfig,
    check_fits,
)
from hwm.models.vla.modeling_vla import GuidedVLA
from hwm.models.vla.text_vla import WordTokenizer, conditioning_text

NORM_FILE = "normalization.json"


def save_policy(folder: str | Path, model: GuidedVLA, normalizer: Normalizer, training: VlaTrainingConfig,
                inference: VlaInferenceConfig, state_dict: dict[str, torch.Tensor] | None = None,
                encoder_fingerprint: str = "") -> Path:
    """Write a policy folder atomically: config.json (its parts and derived values), normalization.json, the
    weights (``state_dict``, e.g. the EMA, or the model's own)."""
    folder = Path(folder)
    tmp = folder.with_name(folder.name + ".tmp")
    tmp.mkdir(parents=True, exist_ok=True)
    save_parts(tmp, TYPE, {"model": model.cfg, "training": training, "inference": inference},
               dataclasses.asdict(model.derived))
    (tmp / NORM_FILE).write_text(json.dumps({**normalizer.to_dict(), "fingerprint": normalizer.fingerprint()},
                                            indent=1, sort_keys=True))
    meta = {"normalizer_fingerprint": normalizer.fingerprint(), "encoder_fingerprint": encoder_fingerprint}
    if state_dict is not None:
        live = {k: v.clone() for k, v in model.state_dict().items()}
        model.load_state_dict(state_dict)
        save_weights(tmp, model, metadata=meta)
        model.load_state_dict(live)
    else:
        save_weights(tmp, model, metadata=meta)
    if folder.exists():
        import shutil

        shutil.rmtree(folder)
    tmp.rename(folder)
    return folder


# A format-1 policy config (one flat VlaConfig) as format 2.
_legacy = legacy_converter(PART_CLASSES, DERIVED_FIELDS, REMOVED_OPTIONS)


def read_policy_config(folder: str | Path) -> tuple[dict[str, Any], VlaDerived]:
    """The parts ({"model": VlaConfig, "training": ..., "inference": ...}) and derived values of a policy."""
    parts, derived = load_parts(folder, TYPE, PART_CLASSES, legacy=_legacy)
    try:
        return parts, VlaDerived(**derived)
    except TypeError as err:
        raise CheckpointError(f"{folder}: bad derived values in config.json: {err}") from None


def load_policy_parts(folder: str | Path, expected_stats: dict | None = None
                      ) -> tuple[GuidedVLA, Normalizer, dict[str, str]]:
    """The network (eval mode, frozen), its normalizer and the weights' metadata; ``model.inference`` holds the
    checkpoint's inference settings."""
    folder = Path(folder)
    parts, derived = read_policy_config(folder)
    cfg = parts["model"]
    norm_path = folder / NORM_FILE
    if not norm_path.is_file():
        raise CheckpointError(f"{folder}: {NORM_FILE} is missing: a policy cannot run without the normalization "
                              "statistics it was trained with")
    try:
        d = json.loads(norm_path.read_text())
        normalizer = Normalizer.from_dict(d)
    except (json.JSONDecodeError, KeyError) as err:
        raise CheckpointError(f"{norm_path}: malformed normalization statistics: {err}") from None
    meta = weights_metadata(folder)  # CheckpointError when missing or its header does not parse
    trained_fp = meta.get("normalizer_fingerprint")
    if trained_fp != normalizer.fingerprint():
        raise CheckpointError(f"{norm_path}: statistics (fingerprint {normalizer.fingerprint()}) differ from those "
                              f"the weights were trained with ({trained_fp}); do not edit or swap {NORM_FILE}")
    if expected_stats is not None:
        want = Normalizer(expected_stats, normalizer.modes)
        if want.fingerprint() != normalizer.fingerprint():
            diff = sorted(k for k in set(expected_stats) | set(normalizer.stats)
                          if k in normalizer.modes and expected_stats.get(k) != normalizer.stats.get(k))
            raise CheckpointError(f"{folder}: trained with other normalization statistics than expected "
                                  f"(differ for {diff}); retrain, or serve with the policy's own statistics")
    model = GuidedVLA(cfg, derived)
    load_weights(folder, model)
    model.prepare_inference()
    model.inference = parts["inference"]
    model.training_cfg = parts["training"]
    return model, normalizer, meta


def with_inference(inference: VlaInferenceConfig, overrides: dict | None) -> VlaInferenceConfig:
    """``inference`` with ``overrides`` applied (typed; a field that changes the trained network is refused)."""
    from hwm.configs import apply_overrides

    names = {f.name for f in dataclasses.fields(VlaInferenceConfig)}
    bad = sorted(set(overrides or {}) - names)
    if bad:
        raise CheckpointError(f"--set: {bad} are not inference settings of a trained policy; settable here: "
                              f"{sorted(names)} (`hwm config show vla`)")
    return apply_overrides(inference, overrides or {})


@dataclass
class StepOutput:
    action: np.ndarray  # (5,) env action in [-1, 1]
    done_prob: float  # completion head: P(the current subtask is done)
    replanned: bool


class VlaPolicy:
    def __init__(self, model: GuidedVLA, normalizer: Normalizer, seed: int = 0,
                 inference: VlaInferenceConfig | None = None):
        self.model, self.normalizer, self.cfg = model, normalizer, model.cfg
        self.inference = inference or getattr(model, "inference", None) or VlaInferenceConfig()
        check_fits(self.cfg, self.inference)
        if self.inference.compile and model._compiled is None:
            model.compile_inference()
        self.tokenizer = WordTokenizer(model.derived.vocab, self.cfg.max_text_tokens)
        self.generator = torch.Generator().manual_seed(seed)
        self.encoder = None
        self._command: np.ndarray | None = None  # tracked commanded pose (command_input)
        self.reset()

    @classmethod
    def load(cls, folder: str | Path, expected_stats: dict | None = None, seed: int = 0,
             overrides: dict | None = None) -> VlaPolicy:
        """``overrides``: inference settings (``VlaInferenceConfig`` fields) in place of the checkpoint's."""
        model, normalizer, _ = load_policy_parts(folder, expected_stats)
        return cls(model, normalizer, seed, with_inference(model.inference, overrides))

    @property
    def encoder_path(self) -> str | None:
        """The frozen encoder the policy was trained with."""
        return self.model.derived.encoder_path

    @property
    def uses_goal(self) -> bool:
        """Whether each step needs the subgoal's phi tokens (the hwm variant)."""
        return self.cfg.uses_goal

    def reset(self, seed: int | None = None) -> None:
        """Forget the queued actions (a new subtask); ``seed`` also restarts the sampling noise and, as at
        the start of an episode, forgets the tracked command (the next observed pose stands in for it)."""
        if seed is not None:
            self.generator.manual_seed(seed)
            self._command = None
        self._queue: deque[np.ndarray] = deque()
        self._key: tuple | None = None

    def set_command(self, command: np.ndarray | None) -> None:
        """The environment's commanded (x, y, z, yaw), when the caller knows it (e.g. after restoring a
        simulator snapshot); otherwise the policy tracks it from its own actions (``command_input``)."""
        self._command = None if command is None else np.asarray(command, dtype=np.float64)[:4].copy()

    def _command_lead(self, q: np.ndarray) -> np.ndarray:
        from hwm.sim.env import WINDUP

        cmd = q[:4] if self._command is None else self._command
        return ((cmd - q[:4]) / WINDUP).astype(np.float32)

    # ------------------------------------------------------------------ inputs
    def attach_encoder(self, encoder) -> None:
        """The frozen φ, needed for image_tokenizer='phi' and for :meth:`goal_from_image`."""
        goal_dim = self.model.derived.goal_dim
        if goal_dim and encoder.dim != goal_dim:
            raise CheckpointError(f"encoder dimension {encoder.dim} != the policy's goal_dim {goal_dim}")
        self.encoder = encoder

    @torch.no_grad()
    def goal_from_image(self, image: np.ndarray) -> torch.Tensor:
        """φ tokens [N, D] of a goal image (HWC uint8): the true f_goal."""
        if self.encoder is None:
            raise CheckpointError("goal_from_image needs the frozen encoder: call attach_encoder first")
        x = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1)[None]
        return self.encoder.encode(x).tokens[0].float()

    def _batch(self, obs: dict, text: str, goal_tokens: torch.Tensor | None) -> dict:
        cfg = self.cfg
        missing = [c for c in cfg.cameras if c not in obs]
        if missing or "observation.state" not in obs:
            raise CheckpointError(f"observation lacks {missing or ['observation.state']} (has {sorted(obs)})")
        q = np.asarray(obs["observation.state"], dtype=np.float32)
        state = np.asarray(self.normalizer.normalize("observation.state", q), dtype=np.float32)
        if cfg.command_input:
            state = np.concatenate([state, self._command_lead(q)])
        batch = {"state": torch.as_tensor(state)[None], "pose": torch.as_tensor(q[:4])[None]}
        imgs = torch.stack([torch.from_numpy(np.ascontiguousarray(obs[c])).permute(2, 0, 1) for c in cfg.cameras])
        if cfg.image_tokenizer == "conv":
            x = imgs.float().div_(255.0)
            if x.shape[-1] != cfg.image_size:
                x = F.interpolate(x, size=(cfg.image_size, cfg.image_size), mode="bilinear", antialias=True,
                                  align_corners=False)
                x = x.mul(255).round().div(255)  # the training frames were stored as uint8 after resizing
            batch["images"] = x[None]
        else:
            if self.encoder is None:
                raise CheckpointError("image_tokenizer='phi' needs the frozen encoder: call attach_encoder first")
            with torch.no_grad():
                batch["image_tokens"] = self.encoder.encode(imgs).tokens.float()[None]
        # A compiled model compiles once per input shape: one text length (8 words holds every logic action).
        ids, mask = self.tokenizer([text], multiple_of=8 if self.inference.compile else 1)
        batch["text_ids"], batch["text_mask"] = ids, mask
        if cfg.uses_goal:
            if goal_tokens is None:
                raise CheckpointError("the hwm policy needs goal_tokens (f_pred or f_goal, [N, D]) every step")
            g = torch.as_tensor(goal_tokens, dtype=torch.float32)
            batch["goal_tokens"] = g[None] if g.dim() == 2 else g
        return batch

    def text_for(self, logic_action: str, instruction: str = "") -> str:
        return conditioning_text(self.cfg.variant, logic_action, instruction)

    # ------------------------------------------------------------------ the per-step interface
    @torch.no_grad()
    def step(self, obs: dict, logic_action: str, goal_tokens: torch.Tensor | None = None,
             instruction: str = "", text: str | None = None) -> StepOutput:
        """``text`` conditions on these words as they are (e.g. a planner's sentence that maps to no action)
        instead of the variant's text for ``logic_action``."""
        text = text if text is not None else self.text_for(logic_action, instruction)
        key = (text, None if goal_tokens is None else id(goal_tokens))
        if key != self._key:
            self._queue.clear()
            self._key = key
        batch = self._batch(obs, text, goal_tokens)
        replanned = not self._queue
        if replanned:
            cfg = self.cfg
            noise = torch.randn(1, cfg.chunk_size, cfg.action_dim, generator=self.generator)
            chunk, logit = self.model.sample_actions(batch, noise=noise, steps=self.inference.num_denoise_steps)
            actions = np.clip(self.normalizer.unnormalize("action", chunk[0]).numpy(), -1.0, 1.0)
            self._queue.extend(actions[: self.inference.n_action_steps])
        else:
            logit = self.model.completion_logit(batch)
        action = self._queue.popleft().astype(np.float32)
        if self.cfg.command_input:  # the caller executes this action: the command moves by env.step's rule
            from hwm.sim.env import advance_command

            q = np.asarray(obs["observation.state"], dtype=np.float64)
            self._command = advance_command(q[:4] if self._command is None else self._command, q, action)
        return StepOutput(action, float(torch.sigmoid(logit[0])), replanned)

    def select_action(self, obs: dict, logic_action: str, goal_tokens: torch.Tensor | None = None,
                      instruction: str = "") -> np.ndarray:
        return self.step(obs, logic_action, goal_tokens, instruction).action

    @torch.no_grad()
    def completion_prob(self, obs: dict, logic_action: str, goal_tokens: torch.Tensor | None = None,
                        instruction: str = "") -> float:
        batch = self._batch(obs, self.text_for(logic_action, instruction), goal_tokens)
        return float(torch.sigmoid(self.model.completion_logit(batch)[0]))


def load_for_recovery(folder: str | Path, encoder: str | Path | None = None, overrides: dict | None = None
                      ) -> VlaPolicy:
    """A guided policy ready for ``hwm data recover`` (``RecoveryJob.policy_loader``): its frozen encoder attached
    when it reads a subgoal; a clear error for a policy that cannot run one subtask at a time. ``overrides``:
    inference settings in place of the checkpoint's."""
    policy = VlaPolicy.load(folder, overrides=overrides)
    if not policy.cfg.trains_on_segments:
        raise CheckpointError(f"{folder} is an unguided policy; recovery data is per subtask (use the logic variant)")
    if policy.uses_goal:
        encoder = encoder or policy.encoder_path
        if not encoder or not Path(encoder).is_dir():
            raise CheckpointError(f"{folder} is a {policy.cfg.variant} policy with a goal expert: it needs the frozen "
                                  f"encoder for its f_goal (--encoder; got {encoder})")
        from hwm.models.encoder.modeling_encoder import load_frozen_encoder

        policy.attach_encoder(load_frozen_encoder(encoder))
    return policy
