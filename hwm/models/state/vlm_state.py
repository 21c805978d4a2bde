"""The ``paper`` state estimator: a local vision-language model (Qwen-VL class in ``transformers``, the paper
uses Qwen3-VL-2B) prompted one-shot, behind the same ``estimate(images, q, candidates)`` interface.

Nothing is downloaded: ``pretrained_path`` must be a local folder. Without such weights on this machine only
the prompt construction and the answer parsing are tested; the answer is filtered to the candidate atoms
and decoded like the tiny model's probabilities (structured: one place per object, one drawer state).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hwm.models.io import CheckpointError
from hwm.models.state.atoms import structured_decode
from hwm.models.state.modeling_state import StateEstimate

_ATOM = re.compile(r"\([a-z][a-z0-9_-]*(?: [a-z][a-z0-9_-]*)*\)")

INSTRUCTIONS = (
    "You see a robot's tabletop scene from the {camera} camera. Which of these facts are true right now? "
    "Candidate facts (PDDL atoms): {candidates}. Each object is in exactly one place: on a surface, in a "
    "container, or grasped by the gripper; (handempty) holds when nothing is grasped. Answer with the true "
    "atoms only, exactly as written above, separated by spaces."
)


@dataclass
class OneShotExample:
    image: np.ndarray  # HWC uint8
    state: str  # its true state, canonical text


def build_messages(candidates: Sequence[str], example: OneShotExample | None, camera: str = "agent-view") -> list:
    """Chat messages (the ``transformers`` multimodal chat format): instructions, the one-shot example image
    with its answer, then the query image. Images appear as ``{"type": "image"}`` placeholders, in order."""
    text = INSTRUCTIONS.format(camera=camera, candidates=" ".join(candidates))
    msgs: list[dict] = []
    if example is not None:
        msgs.append({"role": "user", "content": [{"type": "text", "text": text}, {"type": "image"}]})
        msgs.append({"role": "assistant", "content": [{"type": "text", "text": example.state}]})
    msgs.append({"role": "user", "content": [{"type": "text", "text": text}, {"type": "image"}]})
    return msgs


def parse_answer(answer: str, candidates: Sequence[str]) -> list[str]:
    """The candidate atoms named in a free-text answer (anything else is ignored)."""
    allowed = set(candidates)
    return sorted({a for a in _ATOM.findall(answer.lower()) if a in allowed})


class VlmStateEstimator:
    def __init__(self, pretrained_path: str | Path, example: OneShotExample | None = None,
                 camera: str = "observation.images.agentview", max_new_tokens: int = 128):
        path = Path(pretrained_path)
        if not (path / "config.json").is_file():
            raise CheckpointError(f"no vision-language model at {path} (config.json missing); nothing is downloaded")
        from transformers import AutoModelForImageTextToText, AutoProcessor

        self.processor = AutoProcessor.from_pretrained(str(path), local_files_only=True)
        self.model = AutoModelForImageTextToText.from_pretrained(str(path), local_files_only=True).eval()
        self.example, self.camera, self.max_new_tokens = example, camera, max_new_tokens

    def estimate(self, images: dict[str, np.ndarray], q, candidates: Sequence[str]) -> StateEstimate:
        import torch
        from PIL import Image

        msgs = build_messages(candidates, self.example)
        prompt = self.processor.apply_chat_template(msgs, add_generation_prompt=True)
        imgs = ([Image.fromarray(self.example.image)] if self.example is not None else []) + \
            [Image.fromarray(np.asarray(images[self.camera]))]
        inputs = self.processor(text=[prompt], images=imgs, return_tensors="pt")
        with torch.no_grad():
            out = self.model.generate(**inputs, max_new_tokens=self.max_new_tokens, do_sample=False)
        answer = self.processor.batch_decode(out[:, inputs["input_ids"].shape[1]:], skip_special_tokens=True)[0]
        named = set(parse_answer(answer, candidates))
        probs = {c: float(c in named) for c in candidates}
        return StateEstimate(structured_decode(probs, candidates), probs)
