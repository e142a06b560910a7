"""The embedded OWMM agent: a small network trained here (vlm/fetch/train_agent.py) that reads
what OWMM-Agent reads (8 scene frames, the head view, the instruction, the history) and
writes OWMM-Agent's JSON reply.

    nine images 160 x 120 (agent_image) ─► ONE shared CNN (4 x 4 patch stem, two stride-2
        stages, widths 32-64-96, BatchNorm) ─► F2 (64 x 15 x 20) and F3 (96 x 8 x 10) per image
    MiniLM (frozen, 384-d, cached per string) of: the instruction, the history line
        (Observation.history_text(), boxes and metric numbers replaced by words), the object phrase
        and the current target receptacle (parsed from the instruction; the goal once the robot
        holds the object)
        ‖ 9 history features of the outcomes (vlm/fetch/actions.read_line) ─► MLP ─► t (128)
    action head:  t-conditioned attention pooling of the ego view's F3 ‖ t ‖ features ─► 4 logits
    frame head:   the same pooling (own weights) on each scene frame's F3 ‖ t ─► one score per
                  frame (MLP + a bilinear match with the target phrase's embedding); a pointer:
                  softmax over the 8 frames
    box head:     F2 ‖ F3 (upsampled) ‖ (x, y) of the REFERENCE image, FiLM from t ‖ action ‖
                  "reference is a scene frame" ─► per cell of a 20 x 15 grid: score, centre
                  offset (±1 cell), width, height; the box is the best cell's
                  (CenterNet-like), in 0..1000 of the reference image

The reference image of a box (`reference_image`) follows the dispatcher
(systems/fetch/dispatcher.py): after "retrieved scene frame k" a nav_to_point box refers to
Image-k until a nav_to_point is run; pick and place boxes always refer to the head view.

Weights: `models/fetch/owmm_embedded.safetensors` (safetensors only; nothing is unpickled).
Metadata: "format" (FORMAT), "arch" (JSON, the keys of ARCH), "meta" (JSON: training
provenance and held-out numbers). Tensors: exactly the network's state dict under "net.".

`EmbeddedAgent.decide(observation)` is deterministic. Scene-frame features are cached by the
image's content (an episode's frames do not change), MiniLM embeddings by string.
"""
from __future__ import annotations

import hashlib
import json
import re
import threading
from collections import OrderedDict
from pathlib import Path

import numpy as np

from common.errors import UserError
from common.paths import REPO
from common.weights import check as check_sha256
from vlm.fetch.actions import ACTIONS, INVALID, read_line
from vlm.fetch.dataset import IMAGE_SIZE, agent_image

WEIGHTS = REPO / "models" / "fetch" / "owmm_embedded.safetensors"
CARD = REPO / "models" / "fetch" / "OWMM_MODEL_CARD.md"
FORMAT = "owmm-embedded-agent/1"
TRAIN_HINT = ("train them with `python app.py train-agent --data DIR [DIR ...] --val DIR "
              "[--out FILE]` (datasets from `python app.py dataset fetch`)")
TEXT_DIM = 384
N_TEXT = 4  # instruction, history, object phrase, target receptacle phrase
HISTORY_KINDS = ("none", *ACTIONS, INVALID)
N_HIST = 3 + len(HISTORY_KINDS)  # reference is a frame, holding, last failed, last kind one-hot

ARCH = {"widths": [32, 64, 96], "text_dim": TEXT_DIM, "n_text": N_TEXT, "hist_feats": N_HIST,
        "t_dim": 128, "text_hidden": 256, "heads": 2, "key_dim": 32, "hidden": 128, "box_dim": 64,
        "image_size": list(IMAGE_SIZE)}
_ARCH_INT = {"text_dim": (TEXT_DIM, TEXT_DIM), "n_text": (N_TEXT, N_TEXT), "hist_feats": (N_HIST, N_HIST),
             "t_dim": (1, 4096), "text_hidden": (1, 8192), "heads": (1, 16), "key_dim": (1, 1024),
             "hidden": (1, 8192), "box_dim": (1, 1024)}


# -- what the text says ---------------------------------------------------------------------------
def _template_patterns():
    try:
        from scenarios.fetch.homes import INSTRUCTION_TEMPLATES
    except ImportError:  # pragma: no cover - the scenarios floor is always there
        INSTRUCTION_TEMPLATES = ()
    out = []
    for t in INSTRUCTION_TEMPLATES:
        p = re.escape(t)
        for key in ("object", "receptacle", "goal"):
            p = p.replace(re.escape("{" + key + "}"), f"(?P<{key}>.+?)")
        out.append(re.compile(r"^\s*" + p + r"\s*$", re.IGNORECASE))
    # Any other phrasing of "<verb> the X from / on / off the Y to / onto / on the Z".
    out.append(re.compile(r"\bthe (?P<object>.+?) (?:that is )?(?:from|on|off) the (?P<receptacle>.+?)"
                          r"(?: and \w+ it| over)? (?:to|onto|on|in|into) the (?P<goal>.+?)\s*[.?!;]?\s*$",
                          re.IGNORECASE))
    return out


_PATTERNS = _template_patterns()
FALLBACK_NAMES = {"object": "object", "receptacle": "receptacle", "goal": "goal"}


def parse_instruction(text: str) -> dict:
    """{"object", "receptacle", "goal"} named in an instruction (the generator's paraphrases,
    else a generic 'the X from the Y to the Z'); generic words when nothing matches."""
    s = " ".join(str(text).split())
    for p in _PATTERNS:
        m = p.match(s) if p is not _PATTERNS[-1] else p.search(s)
        if m:
            return {k: m.group(k).strip() for k in ("object", "receptacle", "goal")}
    return dict(FALLBACK_NAMES)


def _lines(outcomes) -> list[str]:
    return [outcomes] if isinstance(outcomes, str) else [str(o) for o in outcomes]


def _results(outcomes) -> list:
    """The typed outcome of each history line (vlm/fetch/actions.read_line; None for a line
    the dispatcher did not write)."""
    return [read_line(line) for line in _lines(outcomes)]


def _kind(result) -> str:
    """The HISTORY_KINDS entry of one line's outcome."""
    return "none" if result is None else result.action


def reference_image(outcomes, num_frames: int = 8) -> int:
    """The image a nav_to_point box refers to: k (Image-k) when frame k was retrieved and no
    nav_to_point ran since, else 0 (the head view). `outcomes`: the outcome lines, oldest
    first ("Step k: ACTION -> OUTCOME"), or one history string."""
    ref = 0
    for r in _results(outcomes):
        if r is not None:
            ref = r.reference_after(ref)
    return ref if 1 <= ref <= num_frames else 0


def holding(outcomes) -> bool:
    """Whether the outcomes say the robot holds the object (a pick succeeded, no place or
    drop since)."""
    held = False
    for r in _results(outcomes):
        if r is not None:
            held = r.holding_after(held)
    return held


def history_features(outcomes, num_frames: int = 8) -> np.ndarray:
    """(N_HIST,) float32: reference is a scene frame, holding, the last action failed, the
    last action's kind (one-hot over HISTORY_KINDS)."""
    lines = _lines(outcomes)
    last = read_line(lines[-1]) if lines else None
    out = np.zeros(N_HIST, np.float32)
    out[0] = reference_image(lines, num_frames) > 0
    out[1] = holding(lines)
    out[2] = last is not None and last.failed
    out[3 + HISTORY_KINDS.index(_kind(last))] = 1.0
    return out


_BOX_TEXT_RE = re.compile(r"\[[^\[\]]*\]")
_DECIMAL_RE = re.compile(r"[-+]?\d+\.\d+")


def canonical_history(history: str) -> str:
    """The history line with its box coordinates and metric numbers replaced by words
    ("nav_to_point(box)", "base at (x, y)"): they say nothing MiniLM can use, and without
    them an episode's history lines repeat, so far fewer strings are embedded."""
    return _DECIMAL_RE.sub("x", _BOX_TEXT_RE.sub("box", str(history)))


def text_fields(instruction: str, history: str, outcomes) -> list[str]:
    """The N_TEXT strings MiniLM embeds for one decision: the instruction, the canonical
    history line, the object phrase and the current target receptacle."""
    names = parse_instruction(instruction)
    target = names["goal"] if holding(outcomes) else names["receptacle"]
    return [instruction, canonical_history(history), names["object"], target]


# -- the reply ------------------------------------------------------------------------------------
def compose_reply(action: str, info, *, names: dict, held: bool, ref: int = 0) -> str:
    """OWMM-Agent's JSON with the expert's template sentences (skills/fetch/expert.py).
    `info`: the frame id, or a box (x1, y1, x2, y2) of integers in 0..1000."""
    o, r, g = names["object"], names["receptacle"], names["goal"]
    if action == "pick":
        why = f"I am close to the {r} and the {o} is in my view within reach of my arm, so I pick it up."
        summary = f"I reached the {r} and picked up the {o}."
    elif action == "place":
        why = f"I am holding the {o} and the {g} is within reach, so I place it there."
        summary = f"I placed the {o} on the {g}; the task is finished."
    elif action == "search_scene_frame":
        k = int(info)
        if held:
            why = f"I hold the {o} and must find the {g}; Image-{k} shows it."
            summary = f"I picked up the {o} and am looking for the {g}."
        else:
            why = f"I have to find the {r} where the {o} is; Image-{k} shows it."
            summary = f"I am looking for the {r} to pick up the {o}."
    elif held:
        if ref:
            why = f"Image-{ref} shows the {g}; I navigate there with the {o}."
            summary = f"I picked up the {o} and am carrying it to the {g}."
        else:
            why = f"I see the {g} but it is out of reach; I move closer."
            summary = f"I picked up the {o} and am getting closer to the {g}."
    elif ref:
        why = f"Image-{ref} shows the {r} with the {o}; I navigate to the marked point."
        summary = f"I am on my way to the {r} to pick up the {o}."
    else:
        why = f"I can see the {o} but it is out of reach; I move closer."
        summary = f"I am getting closer to the {o} on the {r}."
    ai = int(info) if action == "search_scene_frame" else "<box>[[" + ", ".join(str(int(v)) for v in info) + "]]</box>"
    return json.dumps({"reasoning": why, "action": action, "action_information": ai, "summarization": summary})


def box_to_ints(box01) -> tuple[int, int, int, int]:
    """A box (x1, y1, x2, y2) in 0..1 -> integers in 0..1000 with x1 < x2 and y1 < y2."""
    x1, y1, x2, y2 = (min(1000, max(0, round(1000 * float(v)))) for v in box01)
    x1, y1 = min(x1, 999), min(y1, 999)
    return x1, y1, max(x2, x1 + 1), max(y2, y1 + 1)


# -- the network ----------------------------------------------------------------------------------
def build_net(arch: dict = ARCH):
    import torch
    import torch.nn.functional as F
    from torch import nn

    def conv(cin, cout, k, s):
        return [nn.Conv2d(cin, cout, k, s, k // 2 if k > s else 0, bias=False), nn.BatchNorm2d(cout),
                nn.ReLU(inplace=True)]

    def coords(B, h, w, dtype):
        ys = torch.linspace(-1, 1, h, dtype=dtype).view(1, 1, h, 1).expand(B, 1, h, w)
        xs = torch.linspace(-1, 1, w, dtype=dtype).view(1, 1, 1, w).expand(B, 1, h, w)
        return torch.cat([xs, ys], dim=1)

    class Pool(nn.Module):
        """t-conditioned attention pooling of a feature map (heads ‖ mean, gated by t)."""

        def __init__(self, c, t_dim, heads, key_dim):
            super().__init__()
            self.keys = nn.Conv2d(c + 2, heads * key_dim, 1)
            self.query = nn.Linear(t_dim, heads * key_dim)
            self.gate = nn.Linear(t_dim, heads * c + c)
            self.heads, self.key_dim = heads, key_dim
            self.out_dim = heads * c + c

        def forward(self, f, t):
            B, C, h, w = f.shape
            k = self.keys(torch.cat([f, coords(B, h, w, f.dtype)], 1)).view(B, self.heads, self.key_dim, h * w)
            q = self.query(t).view(B, self.heads, self.key_dim)
            att = (torch.einsum("bhd,bhdn->bhn", q, k) / self.key_dim ** 0.5).softmax(-1)
            pooled = torch.einsum("bhn,bcn->bhc", att, f.flatten(2)).reshape(B, self.heads * C)
            return torch.cat([pooled, f.mean(dim=(2, 3))], 1) * torch.sigmoid(self.gate(t))

    class Net(nn.Module):
        def __init__(self, widths, text_dim, n_text, hist_feats, t_dim, text_hidden, heads, key_dim, hidden,
                     box_dim, image_size):
            super().__init__()
            c1, c2, c3 = widths
            self.stage1 = nn.Sequential(*conv(3, c1, 4, 4))  # 160 x 120 -> 40 x 30
            self.stage2 = nn.Sequential(*conv(c1, c2, 3, 2), *conv(c2, c2, 3, 1))  # -> 20 x 15
            self.stage3 = nn.Sequential(*conv(c2, c3, 3, 2), *conv(c3, c3, 3, 1))  # -> 10 x 8
            self.text = nn.Sequential(nn.Linear(n_text * text_dim + hist_feats, text_hidden), nn.ReLU(inplace=True),
                                      nn.Dropout(0.1), nn.Linear(text_hidden, t_dim), nn.ReLU(inplace=True))
            self.ego_pool = Pool(c3, t_dim, heads, key_dim)
            self.action_head = nn.Sequential(nn.Linear(self.ego_pool.out_dim + t_dim + hist_feats, hidden),
                                             nn.ReLU(inplace=True), nn.Linear(hidden, len(ACTIONS)))
            self.frame_pool = Pool(c3, t_dim, heads, key_dim)
            self.frame_head = nn.Sequential(nn.Linear(self.frame_pool.out_dim + t_dim, hidden), nn.ReLU(inplace=True),
                                            nn.Linear(hidden, 1))
            # Bilinear match of a frame with the target phrase's embedding (and t): names ↔ looks.
            self.frame_key = nn.Linear(self.frame_pool.out_dim, hidden)
            self.frame_query = nn.Linear(text_dim + t_dim, hidden)
            self.text_dim = text_dim
            self.box_in = nn.Conv2d(c2 + c3 + 2, box_dim, 1)
            self.box_film = nn.Linear(t_dim + len(ACTIONS) + 1, 2 * box_dim)
            self.box_mid = nn.Sequential(nn.Conv2d(box_dim, box_dim, 3, 1, 1), nn.ReLU(inplace=True))
            self.box_out = nn.Conv2d(box_dim, 5, 1)

        def encode(self, x):
            """x (M, 3, H, W) in [-0.5, 0.5] -> (F2 (M, c2, 15, 20), F3 (M, c3, 8, 10))."""
            f2 = self.stage2(self.stage1(x))
            return f2, self.stage3(f2)

        def embed_text(self, text, hist):
            """text (B, n_text * text_dim), hist (B, hist_feats) -> t (B, t_dim)."""
            return self.text(torch.cat([text, hist], 1))

        def action_logits(self, ego_f3, t, hist):
            return self.action_head(torch.cat([self.ego_pool(ego_f3, t), t, hist], 1))

        def frame_logits(self, frames_f3, t, text):
            """frames_f3 (B, K, c3, h, w), t, text (B, n_text * text_dim) -> (B, K)."""
            B, K = frames_f3.shape[:2]
            tk = t[:, None].expand(B, K, t.shape[1]).reshape(B * K, -1)
            g = self.frame_pool(frames_f3.flatten(0, 1), tk)
            q = self.frame_query(torch.cat([text[:, -self.text_dim:], t], 1))  # the target phrase is last
            match = torch.einsum("bkd,bd->bk", self.frame_key(g).view(B, K, -1), q) / q.shape[1] ** 0.5
            return self.frame_head(torch.cat([g, tk], 1)).view(B, K) + match

        def box_map(self, f2, f3, t, action_onehot, ref_flag):
            """Reference image features -> (B, 5, 15, 20): score, dx, dy, w, h (raw)."""
            B, _, h, w = f2.shape
            x = torch.cat([f2, F.interpolate(f3, size=(h, w), mode="nearest"), coords(B, h, w, f2.dtype)], 1)
            gamma, beta = self.box_film(torch.cat([t, action_onehot, ref_flag[:, None]], 1)).chunk(2, 1)
            x = torch.relu(self.box_in(x) * (1 + gamma[:, :, None, None]) + beta[:, :, None, None])
            return self.box_out(self.box_mid(x))

    return Net(**arch)


def to_tensor(batch_hwc_uint8: np.ndarray):
    """(M, H, W, 3) uint8 -> (M, 3, H, W) float32 in [-0.5, 0.5]."""
    import torch

    a = np.ascontiguousarray(batch_hwc_uint8)
    if not a.flags.writeable:
        a = a.copy()
    return torch.from_numpy(a).permute(0, 3, 1, 2).float() / 255.0 - 0.5


def decode_boxes(box_map, cells=None):
    """(B, 5, gh, gw) raw box maps -> (boxes (B, 4) in 0..1 as (x1, y1, x2, y2), cells (B,)):
    the box of `cells` (flat cell index per row; default: the best-scoring cell)."""
    import torch

    B, _, gh, gw = box_map.shape
    flat = box_map.flatten(2)  # (B, 5, N)
    if cells is None:
        cells = flat[:, 0].argmax(1)
    v = flat[torch.arange(B), 1:, cells]  # (B, 4)
    i, j = cells // gw, cells % gw
    cx = (j.to(v.dtype) + 0.5 + (2 * torch.sigmoid(v[:, 0]) - 1)) / gw
    cy = (i.to(v.dtype) + 0.5 + (2 * torch.sigmoid(v[:, 1]) - 1)) / gh
    w, h = torch.sigmoid(v[:, 2]), torch.sigmoid(v[:, 3])
    boxes = torch.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], 1).clamp(0, 1)
    return boxes, cells


# -- the weights file ------------------------------------------------------------------------------
_DTYPES = {"float32": "F32", "int64": "I64"}


def _bad(path: Path, what: str) -> UserError:
    return UserError(" ".join(f"{path}: {what}".split()) + f"; {TRAIN_HINT}")


def save_weights(path: Path, net, arch: dict, meta: dict) -> None:
    """Writes the weights atomically (a temporary file beside it, then renamed)."""
    import os

    from safetensors.torch import save_file

    tensors = {f"net.{k}": v.detach().contiguous().clone() for k, v in net.state_dict().items()}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    save_file(tensors, str(tmp), metadata={"format": FORMAT, "arch": json.dumps(arch), "meta": json.dumps(meta)})
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def check_arch(metadata: dict, path: Path) -> tuple[dict, dict]:
    """(arch, meta) from a weights file's metadata, or one line naming the file and key."""
    if metadata.get("format") != FORMAT:
        raise _bad(path, f"metadata 'format' is {metadata.get('format')!r}, not {FORMAT!r} "
                         "(not a weights file of the embedded OWMM agent)")
    try:
        arch = json.loads(metadata.get("arch", ""))
        meta = json.loads(metadata.get("meta", "{}"))
    except (ValueError, RecursionError) as e:
        raise _bad(path, f"metadata is not JSON ({e})") from None
    if not isinstance(arch, dict) or set(arch) != set(ARCH):
        raise _bad(path, f"config mismatch: metadata 'arch' must have the keys {sorted(ARCH)}, got "
                         f"{sorted(arch) if isinstance(arch, dict) else type(arch).__name__}")
    for key, (lo, hi) in _ARCH_INT.items():
        v = arch[key]
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise _bad(path, f"config mismatch: arch.{key} = {v!r}, expected an integer in [{lo}, {hi}]")
    for key, n in (("widths", 3), ("image_size", 2)):
        v = arch[key]
        if not (isinstance(v, list) and len(v) == n and all(isinstance(x, int) and not isinstance(x, bool)
                                                             and 1 <= x <= 4096 for x in v)):
            raise _bad(path, f"config mismatch: arch.{key} = {v!r}, expected {n} positive integers")
    if arch["image_size"] != list(IMAGE_SIZE):
        raise _bad(path, f"config mismatch: arch.image_size {arch['image_size']} is not the agent's "
                         f"image size {list(IMAGE_SIZE)}")
    if not isinstance(meta, dict):
        raise _bad(path, "metadata 'meta' must be a JSON object")
    return arch, meta


def load_weights(path: Path):
    """(net in eval mode, arch, meta) from a weights file (checked against the sha256
    models/weights.sha256 records for it, if any); one-line UserError otherwise."""
    import torch
    from safetensors import SafetensorError
    from safetensors.torch import safe_open

    if not path.is_file():
        raise UserError(f"{path}: embedded OWMM agent weights missing; {TRAIN_HINT}")
    check_sha256(path)  # a file models/weights.sha256 lists must have its recorded hash
    try:
        with safe_open(str(path), framework="pt") as f:
            arch, meta = check_arch(f.metadata() or {}, path)
            net = build_net(arch)
            expected = {f"net.{k}": (tuple(v.shape), _DTYPES.get(str(v.dtype).removeprefix("torch."), str(v.dtype)))
                        for k, v in net.state_dict().items()}
            names = set(f.keys())
            missing = sorted(set(expected) - names)
            extra = sorted(names - set(expected))
            if missing or extra:
                which = f"tensor {missing[0]!r} missing" if missing else f"unexpected tensor {extra[0]!r}"
                raise _bad(path, f"config mismatch: {which} ({len(missing)} missing, {len(extra)} unexpected)")
            for name, (shape, dtype) in expected.items():
                sl = f.get_slice(name)
                got = (tuple(int(n) for n in sl.get_shape()), str(sl.get_dtype()))
                if got != (shape, dtype):
                    raise _bad(path, f"config mismatch: tensor {name!r} is {got[1]} {list(got[0])}, the model "
                                     f"expects {dtype} {list(shape)}")
            tensors = {k: f.get_tensor(k) for k in expected}
    except (SafetensorError, OSError) as e:
        raise UserError(f"{path}: not a valid weights file of the embedded OWMM agent "
                        f"({' '.join(str(e).split())}); {TRAIN_HINT}") from None
    for name, t in tensors.items():
        if t.is_floating_point() and not bool(torch.isfinite(t).all()):
            raise _bad(path, f"tensor {name!r} holds NaN or infinite values")
    net.load_state_dict({k[4:]: v for k, v in tensors.items()})
    net.eval()
    return net, arch, meta


# -- the agent ------------------------------------------------------------------------------------
class EmbeddedAgent:
    """The trained network as an OWMM policy (`decide(observation) -> str`)."""

    name = "embedded"
    FRAME_CACHE = 64  # scene-frame feature maps kept (8 per episode)
    TEXT_CACHE = 4096  # MiniLM embeddings kept

    def __init__(self, *, net, arch: dict, meta: dict, path: Path, threads: int = 1):
        import torch

        from rag.embedder import Embedder

        self._torch = torch
        if torch.get_num_threads() != int(threads):
            torch.set_num_threads(int(threads))
        self.net, self.arch, self.meta, self.path = net, arch, meta, Path(path)
        self._embedder = Embedder()
        self._text: dict[str, np.ndarray] = {}
        self._frames: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    @classmethod
    def load(cls, path: Path | str | None = None, threads: int = 1) -> EmbeddedAgent:
        p = Path(path) if path is not None else WEIGHTS
        net, arch, meta = load_weights(p)
        agent = cls(net=net, arch=arch, meta=meta, path=p, threads=threads)
        agent.warm_up()
        return agent

    def warm_up(self) -> None:
        """One decision on blank images: pays torch's lazy set-up and MiniLM's first call
        here instead of in the first real decision (its features are not kept)."""
        from vlm.fetch.observation import FrameView, make_observation

        blank = np.zeros((IMAGE_SIZE[1], IMAGE_SIZE[0], 3), np.uint8)
        obs = make_observation(step=1, instruction="Move the mug from the table to the shelf.",
                               frames=[FrameView(index=k, rgb=blank) for k in range(1, 9)], rgb=blank,
                               depth=np.ones(blank.shape[:2], np.float32))
        self.decide(obs)
        self._frames.clear()

    def _embed(self, texts: list[str]) -> np.ndarray:
        missing = list(dict.fromkeys(t for t in texts if t not in self._text))
        if missing:
            if len(self._text) + len(missing) > self.TEXT_CACHE:
                self._text.clear()
            for t, e in zip(missing, self._embedder.encode(missing)):
                self._text[t] = e
        return np.concatenate([self._text[t] for t in texts])

    def _frame_features(self, images: list[np.ndarray]):
        """(F2, F3) of each image, the scene frames from the cache when seen before."""
        torch = self._torch
        keys = [hashlib.blake2b(im.tobytes(), digest_size=16).digest() for im in images]
        for im, k in zip(images, keys):
            if k not in self._frames:  # one image per pass: its features never depend on the batch
                self._frames[k] = self.net.encode(to_tensor(im[None]))
        out = [self._frames[k] for k in keys]
        for k in keys:
            self._frames.move_to_end(k)
        while len(self._frames) > self.FRAME_CACHE:
            self._frames.popitem(last=False)
        return torch.cat([o[0] for o in out]), torch.cat([o[1] for o in out])

    def decide(self, observation) -> str:
        with self._lock:
            return self._decide(observation)

    def _decide(self, observation) -> str:
        torch = self._torch
        obs = observation
        frames = list(obs.frames)
        ids = [int(f.index) for f in frames]
        names = parse_instruction(obs.instruction)
        held = holding(obs.outcomes)
        ref = reference_image(obs.outcomes, max(ids) if ids else 8)
        text = self._embed(text_fields(obs.instruction, obs.history_text(), obs.outcomes))
        hist = history_features(obs.outcomes, max(ids) if ids else 8)
        with torch.inference_mode():
            ego = agent_image(obs.rgb)
            f2e, f3e = self.net.encode(to_tensor(ego[None]))
            t = self.net.embed_text(torch.from_numpy(text[None]), torch.from_numpy(hist[None]))
            action = ACTIONS[int(self.net.action_logits(f3e, t, torch.from_numpy(hist[None])).argmax(1))]
            if not frames and action == "search_scene_frame":
                action = "nav_to_point"
            if action == "search_scene_frame":
                _, f3f = self._frame_features([agent_image(f.rgb) for f in frames])
                k = int(self.net.frame_logits(f3f[None], t, torch.from_numpy(text[None])).argmax(1))
                return compose_reply(action, ids[k], names=names, held=held)
            box_ref = ref if action == "nav_to_point" and ref in ids else 0
            if box_ref:
                f2r, f3r = self._frame_features([agent_image(frames[ids.index(box_ref)].rgb)])
            else:
                f2r, f3r = f2e, f3e
            onehot = torch.zeros(1, len(ACTIONS))
            onehot[0, ACTIONS.index(action)] = 1.0
            boxes, _ = decode_boxes(self.net.box_map(f2r, f3r, t, onehot, torch.tensor([float(box_ref > 0)])))
        return compose_reply(action, box_to_ints(boxes[0].tolist()), names=names, held=held, ref=box_ref)
