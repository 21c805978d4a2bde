"""Training data for the guided VLA: a synchronized dataset held in memory at the policy's resolution.

On CPU the bottleneck is decoding video, so every frame of both cameras is decoded once, resized to
``image_size`` and cached as a ``.npy`` next to the run (``runs/vla_cache``). Each sample is frame t of
a *segment*: the current subtask for the guided variants, the whole episode for the unguided one. Its
action chunk a_t..a_{t+k-1} is padded (``action_is_pad``) past the segment's end, its completion label
is the dataset's ``logic.subtask_done`` (frames after the subtask's effect first holds), and its goal
is the subtask's keyframe (the agent-view image at the end of the subtask), encoded by the frozen φ.
States and actions go through the dataset's :class:`Normalizer`, the same one stored with the policy.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from hwm.data.dataset import DEFAULT_MODES
from hwm.data.lerobot_format import DatasetReader
from hwm.data.normalize import Normalizer
from hwm.errors import HwmError
from hwm.models.common.data_fit import check_fit
from hwm.models.vla.configuration_vla import VlaConfig, VlaTrainingConfig
from hwm.models.vla.text_vla import WordTokenizer, conditioning_text, parse_action_text

GOAL_CAMERA = "observation.images.agentview"
TARGET_KEY = "logic.target_position"


def primitive_type(logic_action: str) -> str:
    """'(put-in butter_1 drawer_1)' -> 'put-in drawer_1': the primitive and its target region."""
    name, args = parse_action_text(logic_action)
    return f"{name} {args[-1]}" if args else name


def resize_frames(frames: np.ndarray, size: int) -> np.ndarray:
    """[T, H, W, 3] uint8 -> [T, 3, size, size] uint8 (antialiased bilinear)."""
    x = torch.from_numpy(frames).permute(0, 3, 1, 2).float()
    if x.shape[-1] != size:
        x = F.interpolate(x, size=(size, size), mode="bilinear", antialias=True, align_corners=False)
    return x.round().clamp(0, 255).to(torch.uint8).numpy()


class FrameStack:
    """Several frame arrays (each [F_i, C, 3, S, S], usually memory-mapped caches) read as one.

    Stacking them with ``np.concatenate`` would copy every frame into memory: 14 datasets of 64 px frames
    from two cameras are 24 GiB, more than this machine has. A batch reads its rows from the parts.
    """

    def __init__(self, parts: list) -> None:
        self.parts = [q for p in parts for q in (p.parts if isinstance(p, FrameStack) else [p])]
        if not self.parts or len({p.shape[1:] for p in self.parts}) != 1:
            raise HwmError("FrameStack needs one or more frame arrays of the same frame shape")
        self.starts = np.cumsum([0] + [len(p) for p in self.parts])
        self.shape = (int(self.starts[-1]), *self.parts[0].shape[1:])
        self.dtype = self.parts[0].dtype

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, index) -> np.ndarray:
        if isinstance(index, slice):
            index = np.arange(len(self))[index]
        rows = np.asarray(index)
        if rows.dtype == bool or not np.issubdtype(rows.dtype, np.integer):
            raise TypeError("FrameStack takes integer rows or a slice")
        flat = np.where(rows < 0, rows + len(self), rows).reshape(-1)
        if flat.size and (flat.min() < 0 or flat.max() >= len(self)):
            raise IndexError(f"row out of range for {len(self)} frames")
        out = np.empty((flat.size, *self.shape[1:]), dtype=self.dtype)
        part = np.searchsorted(self.starts, flat, side="right") - 1
        for k in np.unique(part):
            sel = part == k
            out[sel] = self.parts[k][flat[sel] - self.starts[k]]
        return out.reshape(*rows.shape, *self.shape[1:])


@dataclass
class VlaData:
    images: np.ndarray | FrameStack  # [F, C, 3, S, S] uint8
    state: np.ndarray  # [F, 5] normalized
    action: np.ndarray  # [F, 5] normalized
    done: np.ndarray  # [F] bool
    subtask_done: np.ndarray  # [F] bool (the per-subtask label, also kept for the unguided variant)
    episode: np.ndarray  # [F] dataset episode index
    frame: np.ndarray  # [F] frame index within the episode
    seg_end: np.ndarray  # [F] exclusive global end index of the frame's segment
    text: list[str]  # [F] conditioning text
    logic_action: list[str]  # [F]
    goal_index: np.ndarray  # [F] row in goal_images
    goal_images: np.ndarray  # [G, 3, H, W] uint8 keyframes at the dataset's resolution (phi input)
    normalizer: Normalizer
    target: np.ndarray | None = None  # [F, 3] target offset from the gripper / grounding_scale (or None)
    target_px: np.ndarray | None = None  # [F, C, 2] the target in each camera's image, [-1, 1] (built-in scenes)
    # Sample rows: rows 0..F-1 are the frames themselves; rows after them (``lead_in_frames``) reuse a
    # frame with another subtask's conditioning. ``row_frame`` maps a row to its frame (None: no extra
    # rows). Per-row fields: done, subtask_done, seg_end, text, logic_action, goal_index, target, target_px.
    row_frame: np.ndarray | None = None
    injected: np.ndarray | None = None  # [F] bool: the expert was acting out a deliberate mistake (None: no column)

    def __len__(self) -> int:
        """Sample rows (= frames unless there are lead-in rows)."""
        return len(self.done)

    @property
    def n_frames(self) -> int:
        return len(self.state)

    def frames_of(self, rows: np.ndarray) -> np.ndarray:
        return rows if self.row_frame is None else self.row_frame[rows]

    def correction_mask(self, frames: int) -> np.ndarray:
        """[F] bool per frame: one of the first ``frames`` frames after a stretch of a deliberate mistake
        (logic.injected) ends in the same episode, i.e. the expert correcting it."""
        out = np.zeros(self.n_frames, dtype=bool)
        if self.injected is None or frames < 1:
            return out
        inj = self.injected
        ends = np.flatnonzero(inj[:-1] & ~inj[1:] & (self.episode[:-1] == self.episode[1:])) + 1
        for f in ends:
            span = np.arange(f, min(f + frames, self.n_frames))
            span = span[(self.episode[span] == self.episode[f]) & ~inj[span]]
            out[span] = True
        return out

    def sample_weights(self, balance: bool, primitive_weights: dict[str, float] | None = None,
                       max_segment_frames: int | None = None, skip_injected: bool = False,
                       correction_weight: float = 1.0, correction_frames: int = 20) -> np.ndarray:
        """Per-frame sampling probabilities: a type's mass ~ sqrt(its frames) when balancing, times its
        ``primitive_weights`` entry (a name that matches no frame is an error, not a silent no-op);
        frames of subtask segments longer than ``max_segment_frames`` get none, and with
        ``skip_injected`` neither do frames of the expert's deliberate mistakes; the first
        ``correction_frames`` after such a mistake weigh ``correction_weight`` times more."""
        keep = np.ones(len(self), dtype=bool)
        if max_segment_frames is not None:
            seg_len = np.bincount(self.goal_index)[self.goal_index]  # one goal row per subtask segment
            keep = seg_len <= max_segment_frames
            if not keep.any():
                raise HwmError(f"every subtask segment is longer than max_segment_frames={max_segment_frames}")
        if skip_injected and self.injected is not None:
            keep = keep & ~self.injected[self.frames_of(np.arange(len(self)))]
        types = np.array([primitive_type(a) for a in self.logic_action])
        names, inv = np.unique(types, return_inverse=True)
        kept = np.bincount(inv, weights=keep.astype(float), minlength=len(names))  # a type's frames that can be drawn
        w = np.ones(len(self)) * (np.maximum(kept[inv], 1e-12) ** -0.5 if balance else 1.0)
        if primitive_weights:
            unknown = sorted(set(primitive_weights) - set(names))
            if unknown:
                raise HwmError(f"primitive_weights names {unknown}, not in the data (it has {sorted(names)})")
            w = w * np.array([primitive_weights.get(n, 1.0) for n in names])[inv]
        if correction_weight != 1.0:
            w = w * np.where(self.correction_mask(correction_frames)[self.frames_of(np.arange(len(self)))],
                             correction_weight, 1.0)
        w = w * keep
        if not w.any():
            raise HwmError("no frame can be sampled: primitive_weights / max_segment_frames exclude them all")
        return w / w.sum()


def _cache_path(root: Path, cfg: VlaConfig, cache_dir: Path, n_episodes: int) -> Path:
    key = hashlib.sha256(f"{root.resolve()}|{cfg.image_size}|{cfg.cameras}|{n_episodes}".encode()).hexdigest()[:10]
    return cache_dir / f"{root.name}-{cfg.image_size}px-{key}"


def load_frames(reader: DatasetReader, cfg: VlaConfig, cache_dir: Path | None, n_episodes: int) -> np.ndarray:
    """All frames of the first ``n_episodes`` episodes, [F, C, 3, S, S] uint8 (cached on disk in ``cache_dir``)."""
    missing = [c for c in cfg.cameras if c not in reader.cameras]
    if missing:
        raise HwmError(f"{reader.root} has no camera(s) {missing} (has {reader.cameras})")
    path = _cache_path(reader.root, cfg, cache_dir, n_episodes) if cache_dir else None
    total = sum(e["length"] for e in reader.episodes[:n_episodes])
    if path is not None and (path / "images.npy").is_file():
        imgs = np.load(path / "images.npy", mmap_mode="r")
        if imgs.shape[0] == total:
            return np.ascontiguousarray(imgs)
    out = np.empty((total, len(cfg.cameras), 3, cfg.image_size, cfg.image_size), dtype=np.uint8)
    at = 0
    for ep in tqdm(range(n_episodes), desc=f"decode {reader.root.name}", dynamic_ncols=True):
        n = reader.episodes[ep]["length"]
        for c, cam in enumerate(cfg.cameras):
            out[at:at + n, c] = resize_frames(reader.video(ep, cam), cfg.image_size)
        at += n
    if path is not None:
        path.mkdir(parents=True, exist_ok=True)
        np.save(path / "images.tmp.npy", out)
        (path / "images.tmp.npy").rename(path / "images.npy")
        (path / "meta.json").write_text(json.dumps({"dataset": str(reader.root), "frames": total}))
    return out


def build_data(root: str | Path, cfg: VlaConfig, normalizer: Normalizer | None = None,
               cache_dir: str | Path | None = "runs/vla_cache", max_episodes: int | None = None,
               lead_in_frames: int = 0, need_target: bool = False) -> VlaData:
    """``lead_in_frames``: extra rows per segment from the previous subtask's retreat (training only; see
    ``VlaTrainingConfig.lead_in_frames``); ``need_target``: the grounding losses need logic.target_position."""
    reader = DatasetReader(root)
    check_fit(reader, state_dim=cfg.state_dim, action_dim=cfg.action_dim)
    norm = normalizer or Normalizer(reader.stats, DEFAULT_MODES)
    episodes = range(len(reader) if max_episodes is None else min(max_episodes, len(reader)))
    images = load_frames(reader, cfg, Path(cache_dir) if cache_dir else None, len(episodes))
    has_target = TARGET_KEY in reader.info["features"]
    if need_target and not has_target:
        raise HwmError(f"{reader.root} has no {TARGET_KEY} column, which the grounding losses learn from: "
                       "regenerate it with `hwm data generate`, or train with --set grounding_weight=0")
    state, action, done, sdone, epi, fidx, seg_end, text, acts, goal_index = ([] for _ in range(10))
    target, target_px, injected = [], [], []
    has_injected = "logic.injected" in reader.info["features"]
    projectors = None
    if has_target:
        from hwm.sim.env import camera_projector

        task = reader.episodes[0]["hwm"].get("task", "")
        projectors = [camera_projector(task, cam) for cam in cfg.cameras]
        if any(p is None for p in projectors):
            projectors = None
    if cfg.command_input:
        from hwm.sim.env import WINDUP, command_leads
    goal_images = []
    lead_frames = lead_in_frames if cfg.trains_on_segments else 0
    lead: dict[str, list] = {k: [] for k in ("frame", "seg_end", "text", "act", "goal", "target", "px")}
    at = 0
    for ep in episodes:
        n = reader.episodes[ep]["length"]
        sub = np.asarray(reader.column(ep, "logic.subtask_index"))
        key = np.asarray(reader.column(ep, "logic.keyframe"), dtype=bool)
        la = reader.column(ep, "logic.action")
        d = np.asarray(reader.column(ep, "logic.subtask_done"), dtype=bool)
        instr = reader.episodes[ep]["tasks"][0]
        video = None
        q = np.asarray(reader.column(ep, "observation.state"), dtype=np.float32)
        state.append(norm.normalize("observation.state", q))
        if cfg.command_input:  # replayed from the recorded actions (see VlaConfig.command_input)
            lead_cmd = command_leads(q, np.asarray(reader.column(ep, "action"), dtype=np.float64)) / WINDUP
            state[-1] = np.concatenate([state[-1], lead_cmd.astype(np.float32)], 1)
        if has_target:  # offset from the TCP (q[:3]), so the head's answer is also the reach direction
            world = np.asarray(reader.column(ep, TARGET_KEY), dtype=np.float32)
            target.append((world - q[:, :3]) / cfg.grounding_scale)
            if projectors is not None:
                target_px.append(np.stack([p(world, q) for p in projectors], 1))
        action.append(norm.normalize("action", reader.column(ep, "action")))
        if has_injected:
            injected.append(np.asarray(reader.column(ep, "logic.injected"), dtype=bool))
        last = sub.max()
        prev_frames = None
        for m in np.unique(sub):
            frames = np.flatnonzero(sub == m)
            if lead_frames and prev_frames is not None:
                tail = prev_frames[d[prev_frames]][-lead_frames:]  # the previous step's frames after its effect
                lead["frame"].append(at + tail)
                lead["seg_end"].append(np.full(len(tail), at + frames[-1] + 1))
                lead["goal"].append(np.full(len(tail), len(goal_images)))
                f0 = frames[0]
                lead["text"] += [conditioning_text(cfg.variant, la[f0], instr)] * len(tail)
                lead["act"] += [la[f0]] * len(tail)
                if has_target:  # the new subtask's target (it does not move during the retreat)
                    w0 = np.repeat(world[f0][None], len(tail), 0)
                    lead["target"].append((w0 - q[tail, :3]) / cfg.grounding_scale)
                    if projectors is not None:
                        lead["px"].append(np.stack([p(w0, q[tail]) for p in projectors], 1))
            prev_frames = frames
            keys = frames[key[frames]]
            g = int(keys[-1] if len(keys) else frames[-1])
            goal_index.append(np.full(len(frames), len(goal_images)))
            if cfg.uses_goal:  # only the goal expert needs the keyframe images (decoding costs minutes)
                if video is None:
                    video = reader.video(ep, GOAL_CAMERA)
                goal_images.append(np.ascontiguousarray(video[g].transpose(2, 0, 1)))
            else:
                goal_images.append(None)
            end = at + (frames[-1] + 1 if cfg.trains_on_segments else n)
            seg_end.append(np.full(len(frames), end))
            # The unguided policy's completion head says "is the whole task done?".
            done.append(d[frames] if cfg.trains_on_segments else d[frames] & (m == last))
            sdone.append(d[frames])
            for f in frames:
                text.append(conditioning_text(cfg.variant, la[f], instr))
                acts.append(la[f])
        epi.append(np.full(n, ep))
        fidx.append(np.arange(n))
        at += n
    total = at
    row_frame = None
    if lead["frame"]:
        n_lead = sum(len(f) for f in lead["frame"])
        row_frame = np.concatenate([np.arange(total), *lead["frame"]])
        done.append(np.zeros(n_lead, bool))
        sdone.append(np.zeros(n_lead, bool))
        seg_end += lead["seg_end"]
        goal_index += lead["goal"]
        text += lead["text"]
        acts += lead["act"]
        target += lead["target"]
        target_px += lead["px"]
    return VlaData(images=images[:total], state=np.concatenate(state).astype(np.float32),
                   action=np.concatenate(action).astype(np.float32), done=np.concatenate(done),
                   subtask_done=np.concatenate(sdone), episode=np.concatenate(epi), frame=np.concatenate(fidx),
                   seg_end=np.concatenate(seg_end), text=text, logic_action=acts,
                   goal_index=np.concatenate(goal_index),
                   goal_images=(np.stack(goal_images) if cfg.uses_goal
                                else np.zeros((len(goal_images), 3, 1, 1), np.uint8)),
                   normalizer=norm, target=np.concatenate(target).astype(np.float32) if has_target else None,
                   target_px=np.concatenate(target_px).astype(np.float32) if target_px else None, row_frame=row_frame,
                   injected=np.concatenate(injected) if has_injected else None)


def build_datasets(roots: str | Path | list, cfg: VlaConfig, normalizer: Normalizer | None = None,
                   cache_dir: str | Path | None = "runs/vla_cache", max_episodes: int | None = None,
                   lead_in_frames: int = 0, need_target: bool = False) -> VlaData:
    """One dataset or several (e.g. demonstrations + `hwm data recover` episodes) as one :class:`VlaData`.

    Every part is normalized with the first one's statistics (or ``normalizer``), the one stored with
    the policy; ``max_episodes`` applies to each part.
    """
    roots = [roots] if isinstance(roots, str | Path) else list(roots)
    if not roots:
        raise HwmError("no dataset given")
    if len(roots) > 1 and cfg.image_tokenizer == "phi":
        raise HwmError("image_tokenizer='phi' reads one dataset's feature cache: train on a single dataset")
    first = build_data(roots[0], cfg, normalizer, cache_dir, max_episodes, lead_in_frames, need_target)
    parts = [first] + [build_data(r, cfg, first.normalizer, cache_dir, max_episodes, lead_in_frames, need_target)
                       for r in roots[1:]]
    return concat_data(parts) if len(parts) > 1 else first


def concat_data(parts: list[VlaData]) -> VlaData:
    """Stack datasets; segment ends, episode ids and goal rows are shifted to stay unique."""
    frames = np.cumsum([0] + [p.n_frames for p in parts])[:-1]
    goals = np.cumsum([0] + [len(p.goal_images) for p in parts])[:-1]
    row_frame = None
    if any(p.row_frame is not None for p in parts):
        row_frame = np.concatenate([p.frames_of(np.arange(len(p))) + f for p, f in zip(parts, frames, strict=True)])
    episodes = np.cumsum([0] + [int(p.episode.max()) + 1 for p in parts])[:-1]
    with_target = all(p.target is not None for p in parts)
    with_px = with_target and all(p.target_px is not None for p in parts)
    return VlaData(
        images=FrameStack([p.images for p in parts]), state=np.concatenate([p.state for p in parts]),
        action=np.concatenate([p.action for p in parts]), done=np.concatenate([p.done for p in parts]),
        subtask_done=np.concatenate([p.subtask_done for p in parts]),
        episode=np.concatenate([p.episode + e for p, e in zip(parts, episodes, strict=True)]),
        frame=np.concatenate([p.frame for p in parts]),
        seg_end=np.concatenate([p.seg_end + f for p, f in zip(parts, frames, strict=True)]),
        text=[t for p in parts for t in p.text], logic_action=[a for p in parts for a in p.logic_action],
        goal_index=np.concatenate([p.goal_index + g for p, g in zip(parts, goals, strict=True)]),
        goal_images=np.concatenate([p.goal_images for p in parts]), normalizer=parts[0].normalizer,
        target=np.concatenate([p.target for p in parts]) if with_target else None,
        target_px=np.concatenate([p.target_px for p in parts]) if with_px else None, row_frame=row_frame,
        injected=(np.concatenate([p.injected if p.injected is not None else np.zeros(p.n_frames, bool)
                                  for p in parts]) if any(p.injected is not None for p in parts) else None))


@torch.no_grad()
def encode_goals(goal_images: np.ndarray, encoder, batch: int = 128) -> torch.Tensor:
    """φ tokens [G, N, D] of the keyframe images (the true f_goal)."""
    out = []
    for i in range(0, len(goal_images), batch):
        out.append(encoder.encode(torch.from_numpy(goal_images[i:i + batch])).tokens.float())
    return torch.cat(out)


def augment(images: torch.Tensor, shifts: list[int], color_jitter: float, gen: torch.Generator
            ) -> tuple[torch.Tensor, torch.Tensor]:
    """Random shift (pad + crop, per sample and camera) and colour jitter. [B, C, 3, S, S] in [0, 1].

    Also returns how far the content moved, [B, C, 2] in image coordinates (x, y in [-1, 1] units)."""
    b, c, _, s, _ = images.shape
    x = images.clone()
    moved = torch.zeros(b, c, 2)
    for cam, p in enumerate(shifts):  # one per camera (VlaTrainingConfig.camera_shifts)
        if not p:
            continue
        padded = F.pad(images[:, cam], (p, p, p, p), mode="replicate")
        dx = torch.randint(0, 2 * p + 1, (b,), generator=gen)
        dy = torch.randint(0, 2 * p + 1, (b,), generator=gen)
        x[:, cam] = torch.stack([padded[i, :, dy[i]:dy[i] + s, dx[i]:dx[i] + s] for i in range(b)])
        moved[:, cam] = torch.stack([p - dx, p - dy], -1).float() * 2 / s
    x = x.reshape(b * c, 3, s, s)
    j = color_jitter
    if j:
        def factor() -> torch.Tensor:
            return (1 + (torch.rand(b * c, 1, 1, 1, generator=gen) * 2 - 1) * j)
        x = x * factor()
        mean = x.mean(dim=(1, 2, 3), keepdim=True)
        x = (x - mean) * factor() + mean
        gray = x.mean(dim=1, keepdim=True)
        x = (x - gray) * factor() + gray
        x = x.clamp(0, 1)
    return x.reshape(b, c, 3, s, s), moved


class BatchSampler:
    """Endless batches (dicts of tensors in the model's input format) drawn from ``data``."""

    def __init__(self, data: VlaData, cfg: VlaConfig, training: VlaTrainingConfig, vocab: list[str],
                 goal_tokens: torch.Tensor | None = None, seed: int = 0, train: bool = True, features=None):
        """``train``: augment the images (validation and evaluation read them as they are)."""
        self.data, self.cfg, self.training, self.goal_tokens, self.train = data, cfg, training, goal_tokens, train
        self.features = features  # a FeatureCache of phi tokens per frame (image_tokenizer="phi")
        if cfg.image_tokenizer == "phi" and features is None:
            raise HwmError("image_tokenizer='phi' trains on cached phi features: run `hwm data cache-features`")
        self.rng = np.random.default_rng(seed)
        self.gen = torch.Generator().manual_seed(seed)
        t = training
        self.weights = data.sample_weights(t.balance_primitives, t.primitive_weights, t.max_segment_frames,
                                           t.skip_injected, t.correction_weight, t.correction_frames)
        self.shifts = training.camera_shifts(cfg.cameras)
        self.tokenizer = WordTokenizer(vocab, cfg.max_text_tokens)
        if cfg.uses_goal and goal_tokens is None:
            raise HwmError("the hwm variant trains on goal tokens: pass the phi features of the keyframes")

    def batch(self, idx: np.ndarray) -> dict:
        d, cfg = self.data, self.cfg
        k = cfg.chunk_size
        f = d.frames_of(idx)  # idx are sample rows; images, state and actions are per frame
        steps = f[:, None] + np.arange(k)[None]
        pad = steps >= d.seg_end[idx][:, None]
        steps = np.minimum(steps, d.seg_end[idx][:, None] - 1)
        ids, mask = self.tokenizer([d.text[i] for i in idx])
        out = {"state": torch.from_numpy(d.state[f]), "text_ids": ids, "text_mask": mask,
               "actions": torch.from_numpy(d.action[steps]), "action_is_pad": torch.from_numpy(pad),
               "done": torch.from_numpy(d.done[idx]).float()}
        if d.target is not None:
            out["target"] = torch.from_numpy(d.target[idx])
        if cfg.triangulate_target:  # the raw TCP pose: the normalized q, unnormalized
            q = d.normalizer.unnormalize("observation.state", d.state[f][:, : cfg.state_dim])
            out["pose"] = torch.as_tensor(np.asarray(q, dtype=np.float32)[:, :4])
        if cfg.image_tokenizer == "conv":
            images = torch.from_numpy(d.images[f]).float().div_(255.0)
            moved = torch.zeros(len(idx), images.shape[1], 2)
            if self.train:
                images, moved = augment(images, self.shifts, self.training.color_jitter, self.gen)
            out["images"] = images
            if d.target_px is not None:
                out["target_px"] = torch.from_numpy(d.target_px[idx]) + moved  # [B, C, 2]
        else:
            out["image_tokens"] = torch.stack([torch.stack([
                self.features.tokens(int(d.episode[i]), int(d.frame[i]), cam) for cam in cfg.cameras]) for i in f])
        if cfg.uses_goal:
            out["goal_tokens"] = self.goal_tokens[torch.from_numpy(d.goal_index[idx])]
        return out

    def __iter__(self):
        return self

    def __next__(self) -> dict:
        idx = self.rng.choice(len(self.data), size=self.training.batch_size, p=self.weights)
        return self.batch(idx)
