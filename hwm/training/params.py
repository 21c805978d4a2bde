"""Parameter counts of a component from its config alone: the network is built on the ``meta`` device (shapes,
no memory, no weights read), so ``hwm train recipe --dry-run`` can size even the paper's backbones.

A pretrained backbone is never loaded: where its local folder exists, its ``config.json`` gives the shapes
(through ``transformers``); otherwise the preset's shapes do (or, for backbones whose preset names no shapes,
the published shapes in ``REFERENCE_SHAPES``). Sizes that come from the data (the vocabularies) are those of the
built-in task suite, so a count is exact up to a few embedding rows.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

# Published shapes of the paper's backbones whose presets give none (they load everything from the folder).
REFERENCE_SHAPES: dict[str, dict[str, Any]] = {
    # Qwen3-4B-Instruct-2507 (its config.json): 4.02B parameters, tied embeddings.
    "qwen3-4b": dict(vocab_size=151936, hidden_size=2560, intermediate_size=9728, num_hidden_layers=36,
                     num_attention_heads=32, num_key_value_heads=8, head_dim=128, tie_word_embeddings=True),
    # The language model of Qwen3-VL-2B-Instruct (its text_config); the vision tower is counted separately.
    "qwen3-vl-2b": dict(vocab_size=151936, hidden_size=2048, intermediate_size=6144, num_hidden_layers=28,
                        num_attention_heads=16, num_key_value_heads=8, head_dim=128, tie_word_embeddings=True),
}
QWEN3_VL_2B_VISION = 405_000_000  # its SigLIP-2-style vision tower and merger, about 0.4B (published size)


def _meta():
    import torch

    return torch.device("meta")


def _count(module) -> int:
    return sum(p.numel() for p in module.parameters())


def _reference(path: str | None) -> tuple[str, dict[str, Any]] | None:
    name = Path(path or "").name.lower()
    for key, shapes in REFERENCE_SHAPES.items():
        if key in name:
            return key, shapes
    return None


def _encoder_shape(enc_cfg: Any | None) -> tuple[int, int]:
    """(token width, tokens per image) of the φ an encoder config makes: its folder's config when present."""
    if enc_cfg is None:
        return 0, 0
    size, patch, dim = enc_cfg.image_size, enc_cfg.patch_size, enc_cfg.hidden_size
    if enc_cfg.backbone == "pretrained" and (Path(enc_cfg.pretrained_path or "") / "config.json").is_file():
        from transformers import SiglipVisionConfig

        vc = SiglipVisionConfig.from_pretrained(enc_cfg.pretrained_path)
        size, patch, dim = vc.image_size, vc.patch_size, vc.hidden_size
    return dim, (size // patch) ** 2


def _lora(model, cfg) -> int:
    """Trainable LoRA parameters: rank x (in + out) for every targeted linear layer."""
    import torch

    return sum(cfg.lora_rank * (m.in_features + m.out_features) for name, m in model.named_modules()
               if isinstance(m, torch.nn.Linear) and name.split(".")[-1] in cfg.lora_targets)


def _count_lwm(cfg) -> tuple[int, str]:
    from transformers import Qwen3Config, Qwen3ForCausalLM

    if cfg.backbone == "tiny":
        from hwm.models.lwm.modeling_lwm import LogicalWorldModel
        from hwm.models.lwm.tokenizer_lwm import object_vocabulary, train_tokenizer

        tok = train_tokenizer(["<state> (handempty) <propose> because: action: add: del: missing: | verdict: ok"],
                              object_vocabulary())
        with _meta():
            n = _count(LogicalWorldModel._build_lm(cfg, tok, seed=0))
        return n, "tiny Qwen3 from the config (vocabulary of the task suite's symbols)"
    path = Path(cfg.pretrained_path or "")
    if (path / "config.json").is_file():
        from transformers import AutoConfig, AutoModelForCausalLM

        with _meta():
            lm = AutoModelForCausalLM.from_config(AutoConfig.from_pretrained(str(path)))
        how = f"the config of {path}"
    else:
        ref = _reference(cfg.pretrained_path)
        if ref is None:
            return 0, f"unknown: {path} is absent and its name matches no reference shape"
        with _meta():
            lm = Qwen3ForCausalLM(Qwen3Config(**ref[1]))
        how = f"published {ref[0]} shapes ({path} is absent)"
    n = _count(lm)
    if cfg.lora_rank:
        how += f"; LoRA rank {cfg.lora_rank} trains {_lora(lm, cfg) / 1e6:.1f}M of them"
    return n, how


def _count_encoder(cfg) -> tuple[int, str]:
    from hwm.models.encoder.modeling_encoder import VisionEncoder

    path = Path(cfg.pretrained_path or "")
    if cfg.backbone == "pretrained" and (path / "config.json").is_file():
        from transformers import SiglipVisionConfig, SiglipVisionModel

        with _meta():
            return _count(SiglipVisionModel(SiglipVisionConfig.from_pretrained(str(path)))), f"the config of {path}"
    how = "the config" if cfg.backbone == "tiny" else f"the preset's SigLIP shapes ({path} is absent)"
    with _meta():
        return _count(VisionEncoder(dataclasses.replace(cfg, backbone="tiny"))), how


def _count_vwm(cfg, enc_cfg) -> tuple[int, str]:
    from hwm.models.vwm.modeling_vwm import VisualWorldModel

    dim, tokens = _encoder_shape(enc_cfg)
    how = "the config" if cfg.backbone == "tiny" else "the preset's Gemma shapes (PaliGemma's weights not loaded)"
    with _meta():
        return _count(VisualWorldModel(dataclasses.replace(cfg, backbone="tiny"), feature_dim=dim,
                                       feature_tokens=tokens)), how + f", phi {tokens} x {dim}"


def _count_state(cfg, enc_cfg) -> tuple[int, str]:
    if cfg.backbone == "vlm":  # prompted one-shot, not trained here
        path = Path(cfg.pretrained_path or "")
        if (path / "config.json").is_file():
            from transformers import AutoConfig, AutoModelForImageTextToText

            with _meta():
                return _count(AutoModelForImageTextToText.from_config(AutoConfig.from_pretrained(str(path)))), \
                    f"the config of {path}"
        ref = _reference(cfg.pretrained_path)
        if ref is None:
            return 0, f"unknown: {path} is absent and its name matches no reference shape"
        from transformers import Qwen3Config, Qwen3ForCausalLM

        with _meta():
            n = _count(Qwen3ForCausalLM(Qwen3Config(**ref[1]))) + QWEN3_VL_2B_VISION
        return n, f"published {ref[0]} shapes ({path} is absent)"
    from hwm.models.state.modeling_state import StateClassifier

    dim, tokens = _encoder_shape(enc_cfg)
    with _meta():
        return _count(StateClassifier(cfg, feature_dim=dim, feature_tokens=tokens)), f"the config, phi {tokens} x {dim}"


def _count_vla(cfg, enc_cfg) -> tuple[int, str]:
    from hwm.models.vla.configuration_vla import VlaDerived
    from hwm.models.vla.modeling_vla import GuidedVLA
    from hwm.models.vla.text_vla import build_vocab, suite_texts

    dim, tokens = _encoder_shape(enc_cfg)
    derived = VlaDerived(vocab=build_vocab(suite_texts()), goal_dim=dim, goal_tokens=tokens)
    how = "the config" if cfg.backbone == "tiny" else "the preset's Gemma shapes (PaliGemma's weights not loaded)"
    with _meta():
        n = _count(GuidedVLA(dataclasses.replace(cfg, backbone="tiny"), derived))
    return n, how + f", vocabulary of the task suite ({len(derived.vocab)} words)"


def _count_pixel(cfg) -> tuple[int, str]:
    from hwm.models.vwm.pixel_vwm import PixelSubgoalGenerator

    with _meta():
        return _count(PixelSubgoalGenerator(cfg)), "the config"


def count_parameters(component: str, parts: dict[str, Any], encoder_cfg: Any | None = None) -> tuple[int, str]:
    """(parameters, how they were counted) of ``component`` with config ``parts``; ``encoder_cfg``: the model
    config of the φ encoder it reads (vwm, state, an hwm or phi-token VLA)."""
    cfg = parts["model"]
    if component == "lwm":
        return _count_lwm(cfg)
    if component == "encoder":
        return _count_encoder(cfg)
    if component == "vwm":
        return _count_vwm(cfg, encoder_cfg)
    if component == "state":
        return _count_state(cfg, encoder_cfg)
    if component == "vla":
        return _count_vla(cfg, encoder_cfg)
    return _count_pixel(cfg)
