"""A disk cache of φ features for every frame of a dataset (``hwm data cache-features``).

The encoder is frozen, so its features are computed once. Layout (no pickles):

    CACHE/meta.json                      encoder config, sha256 of its weights, dataset, cameras, N, D
    CACHE/episode_000000.safetensors     "<camera key>.tokens" (T, N, D) fp16, "<camera key>.pooled" (T, D) fp16

Episodes are written one file at a time (tmp + rename), so a killed run resumes where it stopped.
"""

from __future__ import annotations

import hashlib
import json
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file
from tqdm import tqdm

from hwm.data.lerobot_format import CAMERAS, DatasetReader
from hwm.errors import HwmError
from hwm.models.encoder.modeling_encoder import VisionEncoder, _model_folder, load_frozen_encoder
from hwm.models.io import WEIGHTS_FILE

META_FILE = "meta.json"


class FeatureCacheError(HwmError):
    """A feature cache is missing, incomplete, or was made by another encoder."""


def encoder_fingerprint(encoder_path: str | Path) -> str:
    folder = _model_folder(encoder_path)
    w = folder / WEIGHTS_FILE
    data = w.read_bytes() if w.is_file() else (folder / "config.json").read_bytes()
    return hashlib.sha256(data).hexdigest()[:16]


def camera_key(camera: str) -> str:
    return camera if camera.startswith("observation.images.") else f"observation.images.{camera}"


def default_cache_dir(dataset: str | Path) -> Path:
    return Path(dataset) / "features" / "phi"


@torch.no_grad()
def cache_features(dataset: str | Path, encoder_path: str | Path, out: str | Path | None = None,
                   batch_size: int = 256, episodes: Sequence[int] | None = None) -> Path:
    reader = DatasetReader(dataset)
    encoder: VisionEncoder = load_frozen_encoder(encoder_path)
    out = Path(out) if out is not None else default_cache_dir(dataset)
    out.mkdir(parents=True, exist_ok=True)
    fp = encoder_fingerprint(encoder_path)
    meta = {"encoder_path": str(encoder_path), "encoder_sha256": fp, "encoder_config": asdict(encoder.cfg),
            "dataset": str(dataset), "total_episodes": len(reader), "cameras": list(reader.cameras),
            "num_tokens": encoder.num_tokens, "dim": encoder.dim, "dtype": "float16"}
    old = out / META_FILE
    if old.is_file() and json.loads(old.read_text()).get("encoder_sha256") != fp:
        raise FeatureCacheError(f"{out} holds features of another encoder; choose another --out or delete it")
    old.write_text(json.dumps(meta, indent=1))
    todo = [e for e in (episodes if episodes is not None else range(len(reader)))
            if not (out / f"episode_{e:06d}.safetensors").is_file()]
    for ep in tqdm(todo, desc="features", dynamic_ncols=True):
        tensors = {}
        for cam in reader.cameras:
            video = torch.from_numpy(reader.video(ep, cam)).permute(0, 3, 1, 2)
            toks, pooled = [], []
            for chunk in video.split(batch_size):
                o = encoder.encode(chunk)
                toks.append(o.tokens.half().cpu())
                pooled.append(o.pooled.half().cpu())
            tensors[f"{cam}.tokens"] = torch.cat(toks).contiguous()
            tensors[f"{cam}.pooled"] = torch.cat(pooled).contiguous()
        tmp = out / f"episode_{ep:06d}.tmp.safetensors"
        save_file(tensors, str(tmp))
        tmp.rename(out / f"episode_{ep:06d}.safetensors")
    return out


class FeatureCache:
    """Read cached φ features: ``FeatureCache(path).tokens(episode_index, frame_index, camera)`` -> (N, D)."""

    def __init__(self, path: str | Path, encoder_path: str | Path | None = None, max_episodes_in_memory: int = 4096):
        self.path = Path(path)
        meta = self.path / META_FILE
        if not meta.is_file():
            raise FeatureCacheError(f"{self.path} is not a feature cache ({META_FILE} missing); make one with "
                                    "`hwm data cache-features`")
        self.meta = json.loads(meta.read_text())
        if encoder_path is not None and encoder_fingerprint(encoder_path) != self.meta["encoder_sha256"]:
            raise FeatureCacheError(f"{self.path} was made by encoder {self.meta['encoder_path']} "
                                    f"({self.meta['encoder_sha256']}), not by {encoder_path}")
        self.num_tokens, self.dim = int(self.meta["num_tokens"]), int(self.meta["dim"])
        self.cameras = list(self.meta["cameras"])
        self._episodes: OrderedDict[int, dict[str, torch.Tensor]] = OrderedDict()
        self._max = max_episodes_in_memory

    def __len__(self) -> int:
        return int(self.meta["total_episodes"])

    def episode(self, episode_index: int) -> dict[str, torch.Tensor]:
        if episode_index not in self._episodes:
            f = self.path / f"episode_{episode_index:06d}.safetensors"
            if not f.is_file():
                raise FeatureCacheError(f"{f} is missing: the cache is incomplete; rerun `hwm data cache-features`")
            self._episodes[episode_index] = load_file(str(f))
            if len(self._episodes) > self._max:
                self._episodes.popitem(last=False)
        return self._episodes[episode_index]

    def _get(self, episode_index: int, camera: str, kind: str) -> torch.Tensor:
        key = f"{camera_key(camera)}.{kind}"
        ep = self.episode(episode_index)
        if key not in ep:
            raise FeatureCacheError(f"{self.path}: no camera {camera!r} (has {self.cameras})")
        return ep[key]

    def tokens(self, episode_index: int, frame_index: int | slice | torch.Tensor, camera: str = CAMERAS[0],
               dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """(N, D) tokens of one frame (or (T, N, D) for a slice/index tensor)."""
        return self._get(episode_index, camera, "tokens")[frame_index].to(dtype)

    def pooled(self, episode_index: int, frame_index: int | slice | torch.Tensor, camera: str = CAMERAS[0],
               dtype: torch.dtype = torch.float32) -> torch.Tensor:
        return self._get(episode_index, camera, "pooled")[frame_index].to(dtype)

    def episode_tokens(self, episode_index: int, camera: str = CAMERAS[0]) -> torch.Tensor:
        """(T, N, D) fp16 tokens of a whole episode, as stored."""
        return self._get(episode_index, camera, "tokens")
