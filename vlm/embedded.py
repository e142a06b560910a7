"""The embedded yes/no model: a small CNN reads the image, the question is embedded with
all-MiniLM-L6-v2, the two are fused (FiLM), and a head gives the logit of "yes".

    image 160 x 120 RGB ─► CNN (4x4 patch stem, 2 stride-2 stages, 32-48-64 ch) ─► F (64 x 8 x 10)
    F ‖ (x, y) coordinates ─► 1x1 conv ─► keys (32 per cell)
    question ─► MiniLM (384, unit length) ─► 4 attention queries + a channel gate
    4-head attention over the 80 cells pools F; ‖ mean of F; x gate(question)
          ‖ question ─► MLP ─► logit(yes)

The question embeddings of the tree are fixed strings: they are computed once, at training
time, and stored in the weights file (tensor `question_embeddings`, texts in the metadata),
so inference never runs MiniLM for the tree's own questions; any other question is
embedded on first use (MiniLM from the installed package, offline) and cached.

Weights: models/vlm/g1_embedded.safetensors (safetensors only; nothing is unpickled).
`ask_many` encodes the image once and answers every question in one batch: the tree walk
costs one forward pass (`batched = True`).
"""
from __future__ import annotations

import json
import logging
import threading
from pathlib import Path
from typing import Sequence

import numpy as np

from common.errors import UserError
from common.paths import REPO
from common.weights import check as check_sha256
from vlm.backend import BackendBase, as_rgb
from vlm.image import MODEL_SIZE, to_model_input

log = logging.getLogger(__name__)

WEIGHTS = REPO / "models" / "vlm" / "g1_embedded.safetensors"
TRAIN_HINT = ("train it with `python app.py dataset --n 6000 --seed 1000000 --out data/vlm/train && "
              "python app.py dataset --n 1000 --seed 2000000 --out data/vlm/val && "
              "python app.py train --data data/vlm/train --val data/vlm/val`, "
              "or put the released file at models/vlm/g1_embedded.safetensors")
# Intra-op threads for one classification: a 160 x 120 image gains nothing from more
# (1.1 ms for the network on 1 thread here), the cores are shared with the simulation, and
# changing torch's (process-wide) thread count costs ~25 ms each time, so the backend sets
# it once, at construction, and never toggles it per call.
INFER_THREADS = 1

ARCH = {"widths": [40, 80, 112], "q_dim": 384, "heads": 4, "key_dim": 32, "head_hidden": 96,
        "image_size": list(MODEL_SIZE)}


def build_net(arch: dict = ARCH):
    import torch
    from torch import nn

    class Net(nn.Module):
        def __init__(self, widths, q_dim, heads, key_dim, head_hidden, image_size):
            super().__init__()
            w1, w2, w4 = widths

            def block(cin, cout, stride, k=3):
                return [nn.Conv2d(cin, cout, k, stride, k // 2, bias=False), nn.BatchNorm2d(cout),
                        nn.ReLU(inplace=True)]

            self.encoder = nn.Sequential(
                # Patchify stem: 4 x 4 pixels -> one cell (160 x 120 -> 40 x 30).
                nn.Conv2d(3, w1, 4, 4, 0, bias=False), nn.BatchNorm2d(w1), nn.ReLU(inplace=True),
                *block(w1, w2, 2), *block(w2, w2, 1),
                *block(w2, w4, 2), *block(w4, w4, 1),
            )
            # Keys from the features and their (x, y) position: the question's attention
            # can ask "where" (left / right side, in the hand) as well as "what".
            self.keys = nn.Conv2d(w4 + 2, key_dim, 1)
            self.queries = nn.Linear(q_dim, heads * key_dim)
            self.gate = nn.Linear(q_dim, heads * w4 + w4)
            self.head = nn.Sequential(nn.Linear(heads * w4 + w4 + q_dim, head_hidden), nn.ReLU(inplace=True),
                                      nn.Linear(head_hidden, 1))
            self.heads, self.key_dim, self.channels = heads, key_dim, w4

        def encode(self, x):
            """x: (B, 3, H, W) float in [-0.5, 0.5] -> (values (B, C, N), keys (B, d, N), mean (B, C))."""
            f = self.encoder(x)
            B, C, h, w = f.shape
            ys = torch.linspace(-1, 1, h, dtype=f.dtype).view(1, 1, h, 1).expand(B, 1, h, w)
            xs = torch.linspace(-1, 1, w, dtype=f.dtype).view(1, 1, 1, w).expand(B, 1, h, w)
            k = self.keys(torch.cat([f, xs, ys], dim=1)).flatten(2)
            return f.flatten(2), k, f.mean(dim=(2, 3))

        def answer(self, enc, q):
            """enc from `encode`, q (Q, q_dim) -> yes-logits (B, Q)."""
            v, k, mean = enc
            B, C, N = v.shape
            Q = q.shape[0]
            qh = self.queries(q).view(Q, self.heads, self.key_dim)
            att = torch.einsum("qhd,bdn->bqhn", qh, k) / self.key_dim ** 0.5
            att = att.softmax(dim=-1)
            pooled = torch.einsum("bqhn,bcn->bqhc", att, v).reshape(B, Q, self.heads * C)
            feats = torch.cat([pooled, mean[:, None].expand(B, Q, C)], dim=2)
            feats = feats * torch.sigmoid(self.gate(q))[None]
            x = torch.cat([feats, q[None].expand(B, Q, q.shape[1])], dim=2)
            return self.head(x).squeeze(-1)

        def forward(self, x, q):
            return self.answer(self.encode(x), q)

    return Net(**arch)


def to_tensor(batch_hwc_uint8: np.ndarray):
    """(B, H, W, 3) uint8 -> (B, 3, H, W) float32 in [-0.5, 0.5]."""
    import torch

    a = np.ascontiguousarray(batch_hwc_uint8)
    if not a.flags.writeable:
        a = a.copy()
    x = torch.from_numpy(a).permute(0, 3, 1, 2).float()
    return x / 255.0 - 0.5


def embed_questions(questions: Sequence[str]) -> np.ndarray:
    from rag.embedder import Embedder

    return Embedder().encode(list(questions))


def save_weights(path: Path, net, questions: Sequence[str], q_emb: np.ndarray, meta: dict) -> None:
    import torch
    from safetensors.torch import save_file

    tensors = {f"net.{k}": v.detach().contiguous().clone() for k, v in net.state_dict().items()}
    tensors["question_embeddings"] = torch.from_numpy(np.ascontiguousarray(q_emb, dtype=np.float32))
    metadata = {"arch": json.dumps(ARCH), "questions": json.dumps(list(questions)),
                "meta": json.dumps(meta)}
    path.parent.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(path), metadata=metadata)


# What a weights file must hold (EmbeddedBackend checks it before building anything).
# Metadata: "arch" (JSON object with exactly ARCH's keys: positive integers, widths and
# image_size lists; q_dim = MiniLM's 384), "questions" (JSON list of distinct non-empty
# strings), optional "meta" (JSON object). Tensors: exactly the network's state dict for
# that arch under "net.", and "question_embeddings" (len(questions), q_dim), with the
# network's dtypes (F32; I64 for BatchNorm's counters) and finite values.
Q_DIM = 384
_ARCH_LIMITS = {"widths": (3, 1, 4096), "q_dim": (None, Q_DIM, Q_DIM), "heads": (None, 1, 64),
                "key_dim": (None, 1, 4096), "head_hidden": (None, 1, 65536), "image_size": (2, 16, 4096)}
_DTYPES = {"float32": "F32", "float64": "F64", "float16": "F16", "bfloat16": "BF16", "int64": "I64",
           "int32": "I32", "uint8": "U8", "bool": "BOOL"}


def _bad(path: Path, what: str) -> UserError:
    return UserError(" ".join(f"{path}: {what}".split()) + f"; {TRAIN_HINT}")


def check_metadata(metadata: dict, path: Path) -> tuple[dict, list, dict]:
    """(arch, questions, meta) from a weights file's metadata, or one line naming the file
    and the metadata key."""
    parsed = {}
    for key, required in (("arch", True), ("questions", True), ("meta", False)):
        if key not in metadata:
            if required:
                raise _bad(path, f"metadata {key!r} missing (not a weights file of this model)")
            parsed[key] = "{}"
            continue
        parsed[key] = metadata[key]
    try:
        arch = json.loads(parsed["arch"])
        questions = json.loads(parsed["questions"])
        meta = json.loads(parsed["meta"])
    except (ValueError, RecursionError) as e:
        raise _bad(path, f"metadata is not JSON ({e})") from None
    if not isinstance(arch, dict) or set(arch) != set(ARCH):
        raise _bad(path, f"metadata 'arch' must be an object with keys {sorted(ARCH)}, got {str(arch)[:120]}")
    for key, (length, lo, hi) in _ARCH_LIMITS.items():
        value = arch[key]
        items = value if length is not None else [value]
        if length is not None and (not isinstance(value, list) or len(value) != length):
            raise _bad(path, f"metadata arch.{key} must be a list of {length} integers, got {value!r}")
        for v in items:
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                bound = f"{lo}" if lo == hi else f"in [{lo}, {hi}]"
                raise _bad(path, f"metadata arch.{key}: every entry must be an integer {bound}, got {value!r}")
    if (not isinstance(questions, list) or not questions
            or not all(isinstance(q, str) and q.strip() for q in questions)):
        raise _bad(path, "metadata 'questions' must be a non-empty list of non-empty strings")
    if len(set(questions)) != len(questions):
        raise _bad(path, "metadata 'questions' holds a question twice")
    if not isinstance(meta, dict):
        raise _bad(path, f"metadata 'meta' must be a JSON object, got {type(meta).__name__}")
    return arch, questions, meta


def expected_tensors(arch: dict, n_questions: int) -> dict:
    """name -> (shape, safetensors dtype) of every tensor a weights file for `arch` holds."""
    expected = {f"net.{k}": (tuple(v.shape), _DTYPES.get(str(v.dtype).removeprefix("torch."), str(v.dtype)))
                for k, v in build_net(arch).state_dict().items()}
    expected["question_embeddings"] = ((n_questions, arch["q_dim"]), "F32")
    return expected


def check_tensors(header: dict, expected: dict, path: Path) -> None:
    """The file's tensor names, shapes and dtypes against `expected`; one line naming the
    first difference."""
    missing = [k for k in expected if k not in header]
    if missing:
        raise _bad(path, f"tensor {missing[0]!r} missing ({len(missing)} of {len(expected)} expected tensors missing)")
    extra = sorted(set(header) - set(expected))
    if extra:
        raise _bad(path, f"unexpected tensor {extra[0]!r} (not part of the model)")
    for name, (shape, dtype) in expected.items():
        got_shape, got_dtype = header[name]
        if tuple(got_shape) != tuple(shape):
            raise _bad(path, f"tensor {name!r} has shape {list(got_shape)}, the model expects {list(shape)}")
        if got_dtype != dtype:
            raise _bad(path, f"tensor {name!r} has dtype {got_dtype}, the model expects {dtype}")


def load_weights(path: Path | str):
    """(net, arch, questions, meta, tensors) of a weights file, checked as described above
    (the sha256 models/weights.sha256 records for it, if any; metadata, tensor names, shapes,
    dtypes, finite values) before anything is built; a bad
    file is one line naming it. Used by EmbeddedBackend and by `app.py train --init`."""
    import torch
    from safetensors import SafetensorError
    from safetensors.torch import safe_open

    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: embedded VLM weights missing; {TRAIN_HINT}")
    check_sha256(path)  # a file models/weights.sha256 lists must have its recorded hash
    try:
        with safe_open(str(path), framework="pt") as f:
            arch, questions, meta = check_metadata(f.metadata() or {}, path)
            expected = expected_tensors(arch, len(questions))
            header = {}
            for k in f.keys():  # noqa: SIM118 - safe_open is not a dict
                sl = f.get_slice(k)
                header[k] = (tuple(int(n) for n in sl.get_shape()), str(sl.get_dtype()))
            check_tensors(header, expected, path)
            tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
    except (SafetensorError, OSError) as e:
        raise UserError(f"{path}: not a valid embedded VLM weights file ({' '.join(str(e).split())}); "
                        f"{TRAIN_HINT}") from None
    for name, t in tensors.items():
        if t.is_floating_point() and not bool(torch.isfinite(t).all()):
            raise UserError(f"{path}: tensor {name!r} holds NaN or infinite values; {TRAIN_HINT}")
    net = build_net(arch)
    state = {k[4:]: v for k, v in tensors.items() if k.startswith("net.")}
    try:
        net.load_state_dict(state)
    except RuntimeError as e:
        raise UserError(f"{path}: weights do not fit the model ({str(e).splitlines()[0]}); {TRAIN_HINT}") from None
    return net, arch, questions, meta, tensors


class EmbeddedBackend(BackendBase):
    """The trained model as a backend (see the module docstring)."""

    name = "embedded"
    batched = True

    def __init__(self, *, weights: Path | str | None = None):
        import torch

        path = Path(weights) if weights is not None else WEIGHTS
        self.net, arch, self.questions, self.meta, tensors = load_weights(path)
        self.path = path
        self.image_size = tuple(arch["image_size"])
        self.net.eval()
        q = tensors["question_embeddings"].float()
        self._q_cache = {text: q[i] for i, text in enumerate(self.questions)}
        self._lock = threading.Lock()
        self._torch = torch
        if torch.get_num_threads() != INFER_THREADS:
            torch.set_num_threads(INFER_THREADS)
        # The first calls pay lazy kernel set-up (~100 ms); pay it here, with a camera-sized
        # image and the whole question table, so the first real image is as fast as the rest.
        for _ in range(2):
            self.ask_many(np.zeros((480, 640, 3), np.uint8), self.questions)

    @property
    def min_confidence(self) -> float | None:
        """The confidence threshold calibrated on the held-out split at training (None in
        files from before it was stored)."""
        v = self.meta.get("min_confidence")
        return float(v) if isinstance(v, (int, float)) and 0.0 <= v <= 1.0 else None

    def _question_tensor(self, questions: Sequence[str]):
        missing = [q for q in questions if q not in self._q_cache]
        if missing:
            emb = embed_questions(missing)
            for text, e in zip(missing, emb):
                self._q_cache[text] = self._torch.from_numpy(e.copy())
        return self._torch.stack([self._q_cache[q] for q in questions])

    def p_yes(self, image: np.ndarray, questions: Sequence[str]) -> np.ndarray:
        torch = self._torch
        x = to_tensor(to_model_input(as_rgb(image), self.image_size)[None])
        q = self._question_tensor(questions)
        with self._lock, torch.inference_mode():
            logits = self.net(x, q)[0]
        return torch.sigmoid(logits).numpy().astype(float)

    def ask(self, image: np.ndarray, question: str) -> tuple[bool, float]:
        return self.ask_many(image, [question])[0]

    def ask_many(self, image: np.ndarray, questions: Sequence[str]) -> list[tuple[bool, float]]:
        return [(bool(p >= 0.5), float(p)) for p in self.p_yes(image, list(questions))]
