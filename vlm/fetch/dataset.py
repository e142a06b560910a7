"""The Fetch agent dataset on disk: decision samples (the nine images an agent sees, the
instruction, the history and the expert's gold reply), written by `app.py dataset fetch`
(diagrams/fetch/dataset.py) and read by `app.py train-agent` and benchmarks/owmm_steps.py.

Layout of a dataset directory:

    manifest.json        {"format": FORMAT, "split", "episodes", "decisions", "image_size": [W, H],
                          "shards": [...], "generator": {...}}  (written last: its presence
                          means the dataset is complete)
    shard_00000.npz      one shard of up to `episodes_per_shard` episodes:
        frames     (E, 8, H, W, 3) uint8   each episode's scene frames in pose-graph order (Image-1..8)
        ego        (N, H, W, 3) uint8      the head view at each decision
        ego_depth  (N, H, W) float16       its depth [m] (inf where nothing)
        episode    (N,) int32              index of the sample's episode in this shard
        perm       (N, 8) int8             the sample's frame order: its Image-k is stored frame perm[k-1]
                                           (0-based); OWMM-Agent shuffles the frames per sample
        meta       0-d str                 JSON: {"episodes": [{seed, instruction, kinds}], "samples": [...]}

A sample's meta (every frame id and text is already in the sample's own frame order):
    step, instruction, outcomes, summaries, history (Observation.history_text()),
    reply (the gold JSON), action, frame (1..8, 0 unless search_scene_frame),
    box ([x1, y1, x2, y2] in 0..1000, or null), box_image (0 = the ego view, k = Image-k: the
    image the box refers to; -1 without a box).

Images are stored at `image_size` by `agent_image`, the same downscale an agent applies to
the camera's image at run time (so training and running see the same pixels).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common.errors import UserError
from common.jsonio import atomic_open, write_json

FORMAT = "owmm-fetch-decisions/1"
IMAGE_SIZE = (160, 120)  # stored (W, H)
NUM_FRAMES = 8


def agent_image(rgb, size: tuple[int, int] = IMAGE_SIZE) -> np.ndarray:
    """(H, W, 3) uint8 at size (W, H) by area averaging (PIL's BOX filter) of an RGB(A) image."""
    from PIL import Image

    a = np.asarray(rgb)[..., :3]
    if a.shape[1] == size[0] and a.shape[0] == size[1]:
        return np.ascontiguousarray(a, dtype=np.uint8)
    return np.asarray(Image.fromarray(np.ascontiguousarray(a, dtype=np.uint8)).resize(size, Image.BOX))


def agent_depth(depth, size: tuple[int, int] = IMAGE_SIZE) -> np.ndarray:
    """(H, W) float16 depth at size (W, H): nearest sample at each output pixel's centre
    (averaging across an edge would invent depths; inf stays inf)."""
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim == 3:
        d = d[:, :, 0]
    h, w = d.shape
    rows = ((np.arange(size[1]) + 0.5) * h / size[1]).astype(int)
    cols = ((np.arange(size[0]) + 0.5) * w / size[0]).astype(int)
    return d[rows][:, cols].astype(np.float16)


@dataclass
class _Pending:
    frames: list = field(default_factory=list)
    ego: list = field(default_factory=list)
    depth: list = field(default_factory=list)
    episode: list = field(default_factory=list)
    perm: list = field(default_factory=list)
    episodes: list = field(default_factory=list)
    samples: list = field(default_factory=list)


class DatasetWriter:
    """Writes shards as episodes come in; `close(generator=...)` writes manifest.json."""

    def __init__(self, out_dir: Path | str, *, split: str, image_size=IMAGE_SIZE, episodes_per_shard: int = 100):
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / "manifest.json").unlink(missing_ok=True)
        self.split = split
        self.image_size = tuple(int(v) for v in image_size)
        self.per_shard = int(episodes_per_shard)
        self.shards: list[str] = []
        self.n_episodes = 0
        self.n_decisions = 0
        self._p = _Pending()

    def add_episode(self, *, seed: int, instruction: str, frames, kinds=(), decisions) -> None:
        """`frames`: the 8 scene-frame RGBs (pose-graph order; any size). `decisions`: a list
        of (ego_rgb, ego_depth, perm, meta) with `perm` the sample's frame order (8 ints,
        0-based) and `meta` the sample fields of the module docstring."""
        p = self._p
        if len(frames) != NUM_FRAMES:
            raise ValueError(f"seed {seed}: {len(frames)} scene frames, expected {NUM_FRAMES}")
        e = len(p.episodes)
        p.frames.append(np.stack([agent_image(f, self.image_size) for f in frames]))
        p.episodes.append({"seed": int(seed), "instruction": instruction, "kinds": list(kinds)})
        for ego, depth, perm, meta in decisions:
            perm = np.asarray(perm, dtype=np.int8)
            if sorted(perm.tolist()) != list(range(NUM_FRAMES)):
                raise ValueError(f"seed {seed}: perm {perm.tolist()} is not a permutation of 0..7")
            p.ego.append(agent_image(ego, self.image_size))
            p.depth.append(agent_depth(depth, self.image_size))
            p.episode.append(e)
            p.perm.append(perm)
            p.samples.append(dict(meta, seed=int(seed)))
        self.n_episodes += 1
        self.n_decisions += len(decisions)
        if len(p.episodes) >= self.per_shard:
            self._flush()

    def _flush(self) -> None:
        p = self._p
        if not p.episodes:
            return
        name = f"shard_{len(self.shards):05d}.npz"
        w, h = self.image_size
        with atomic_open(self.dir / name, "wb") as fh:
            np.savez_compressed(
                fh, frames=np.stack(p.frames),
                ego=np.stack(p.ego) if p.ego else np.zeros((0, h, w, 3), np.uint8),
                ego_depth=np.stack(p.depth) if p.depth else np.zeros((0, h, w), np.float16),
                episode=np.asarray(p.episode, np.int32), perm=np.asarray(p.perm, np.int8).reshape(-1, NUM_FRAMES),
                meta=np.asarray(json.dumps({"episodes": p.episodes, "samples": p.samples})))
        self.shards.append(name)
        self._p = _Pending()

    def close(self, *, generator: dict | None = None) -> dict:
        self._flush()
        manifest = {"format": FORMAT, "split": self.split, "episodes": self.n_episodes,
                    "decisions": self.n_decisions, "image_size": list(self.image_size),
                    "shards": self.shards, "generator": generator or {}}
        write_json(self.dir / "manifest.json", manifest, indent=1, newline=False)
        return manifest


@dataclass(frozen=True)
class Shard:
    """One shard in memory. `images(i)` -> (9, H, W, 3): the sample's Image-1..8 (in its own
    frame order) and the ego view (Image-9)."""

    frames: np.ndarray
    ego: np.ndarray
    ego_depth: np.ndarray
    episode: np.ndarray
    perm: np.ndarray
    episodes: list
    samples: list

    def __len__(self) -> int:
        return len(self.samples)

    def images(self, i: int) -> np.ndarray:
        f = self.frames[self.episode[i]][self.perm[i].astype(int)]
        return np.concatenate([f, self.ego[i][None]], axis=0)


def read_manifest(path: Path | str) -> dict:
    d = Path(path)
    m = d / "manifest.json"
    if not m.is_file():
        raise UserError(f"{d}: not a complete Fetch agent dataset (no manifest.json; was it interrupted?)")
    try:
        manifest = json.loads(m.read_text())
    except ValueError as e:
        raise UserError(f"{m}: not valid JSON ({e})") from None
    if manifest.get("format") != FORMAT:
        raise UserError(f"{m}: format: {manifest.get('format')!r} is not {FORMAT!r}")
    return manifest


def load_shard(path: Path | str) -> Shard:
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            return Shard(frames=z["frames"], ego=z["ego"], ego_depth=z["ego_depth"], episode=z["episode"],
                         perm=z["perm"], episodes=meta["episodes"], samples=meta["samples"])
    except (OSError, ValueError, KeyError) as e:
        raise UserError(f"{path}: cannot read the shard ({type(e).__name__}: {e})") from None


def iter_shards(path: Path | str):
    d = Path(path)
    for name in read_manifest(d)["shards"]:
        yield load_shard(d / name)
