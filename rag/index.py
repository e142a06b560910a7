"""FAISS indexes over normalised embeddings (inner product = cosine).

- "flat": exact search, `IndexFlatIP` inside an `IndexIDMap2`. The default; the databases
  hold tens of entries, for which exact search takes microseconds.
- "hnsw": `IndexHNSWFlat` (inner product) inside an `IndexIDMap2`, for large databases.
  No training; recall is set by `hnsw_ef_search`.
- "ivf": `IndexIVFFlat` (inner product, flat coarse quantizer) inside an `IndexIDMap2`;
  trained on the vectors it indexes (k-means, fixed seed); recall is set by `ivf_nprobe`.

Ids are int64 positions into the list of entries the caller keeps.
"""
from __future__ import annotations

from dataclasses import dataclass

import faiss
import numpy as np

import rag.embedder  # noqa: F401  (quiets the faiss.loader INFO lines before faiss loads)
from common.errors import UserError

INDEX_KINDS = ("flat", "hnsw", "ivf")


@dataclass(frozen=True, kw_only=True)
class IndexConfig:
    """How to build the index. The approximate parameters are the ones the scale benchmark
    (benchmarks/retrieval.py) measured at 100,000 entries: recall@1 >= 0.99 there."""

    # One of INDEX_KINDS.
    kind: str = "flat"
    # HNSW: neighbours per node, candidate-list sizes at build and at query time.
    hnsw_m: int = 32
    hnsw_ef_construction: int = 80
    hnsw_ef_search: int = 128
    # IVF: number of cells (None = about 4 * sqrt(n), at least 1 and at most n) and
    # cells visited per query.
    ivf_nlist: int | None = None
    ivf_nprobe: int = 32
    # Seed of the IVF k-means (determinism).
    seed: int = 1234


class VectorIndex:
    """A FAISS index with int64 ids; search returns cosine scores, best first."""

    def __init__(self, *, vectors: np.ndarray, ids: np.ndarray | None = None,
                 config: IndexConfig = IndexConfig()):
        if config.kind not in INDEX_KINDS:
            raise UserError(f"index kind {config.kind!r} not one of {', '.join(INDEX_KINDS)}")
        x = np.ascontiguousarray(vectors, dtype=np.float32)
        if x.ndim != 2 or x.shape[0] == 0:
            raise UserError("cannot build an index over an empty database")
        if not np.all(np.isfinite(x)):
            raise UserError("embedding vectors contain NaN or infinity")
        n, d = x.shape
        ids = np.arange(n, dtype=np.int64) if ids is None else np.ascontiguousarray(ids, dtype=np.int64)
        if ids.shape != (n,):
            raise ValueError(f"ids must have shape ({n},), got {ids.shape}")
        self.config = config
        self.dim = d
        self.kind = config.kind
        self._inner = self._make_inner(x, config)
        self._index = faiss.IndexIDMap2(self._inner)
        self._index.add_with_ids(x, ids)

    @staticmethod
    def _make_inner(x: np.ndarray, config: IndexConfig):
        n, d = x.shape
        if config.kind == "flat":
            return faiss.IndexFlatIP(d)
        if config.kind == "hnsw":
            inner = faiss.IndexHNSWFlat(d, config.hnsw_m, faiss.METRIC_INNER_PRODUCT)
            inner.hnsw.efConstruction = config.hnsw_ef_construction
            inner.hnsw.efSearch = config.hnsw_ef_search
            return inner
        nlist = config.ivf_nlist or int(round(4 * np.sqrt(n)))
        nlist = max(1, min(nlist, n))
        quantizer = faiss.IndexFlatIP(d)
        inner = faiss.IndexIVFFlat(quantizer, d, nlist, faiss.METRIC_INNER_PRODUCT)
        inner.cp.seed = config.seed
        # Quiet when there are few points per cell (small databases).
        inner.cp.min_points_per_centroid = 1
        inner.train(x)
        inner.nprobe = min(config.ivf_nprobe, nlist)
        return inner  # faiss' Python wrapper keeps `quantizer` alive with `inner`

    @property
    def ntotal(self) -> int:
        return int(self._index.ntotal)

    def search(self, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(scores, ids), each (nq, k'), k' = min(k, ntotal), best first. Missing = id -1."""
        q = np.ascontiguousarray(queries, dtype=np.float32)
        if q.ndim == 1:
            q = q[None, :]
        k = max(1, min(int(k), self.ntotal))
        scores, ids = self._index.search(q, k)
        return scores, ids

    def memory_bytes(self) -> int:
        """Size of the serialised index: a fair measure of its memory."""
        return int(faiss.serialize_index(self._index).size)
