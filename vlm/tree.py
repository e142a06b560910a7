"""The sequential yes/no question tree (vlm/questions/g1.yaml) and its walk.

`QuestionTree.classify(backend, image)` starts at the root, asks the node's question,
follows the answer to the next node, and stops at a leaf: a task label or `unknown`.
The trace keeps (question, "yes"/"no", probability of that answer) for every step.

Confidence = the product of the answer probabilities along the path: the probability of
the whole path when the answers are taken as independent (for a path of k confident
answers it stays near 1; a single doubtful answer, p = 0.6, pulls it to <= 0.6). The
product is never above the minimum, so it is the more cautious of the two choices.
An `unknown` leaf gives label "" and confidence 0.0: there is no label to be right,
and retrieval (RagSelector) turns an empty label into its safe fallback.

A batched backend (backend.batched) answers every question of the tree in one call and
the walk reads its answers; otherwise only the questions on the path are asked.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from common.errors import UserError
from common.types import TaskInference

QUESTIONS_DIR = Path(__file__).resolve().parent / "questions"
G1_TREE = QUESTIONS_DIR / "g1.yaml"
NONE_SCENE = "none"


@dataclass(frozen=True, kw_only=True)
class Node:
    key: str
    question: str
    yes: str
    no: str
    # Ground truth: "any" or "all" of these object kinds visible (see g1.yaml's header).
    mode: str
    kinds: tuple[str, ...]

    def truth(self, visible) -> bool:
        hits = [k in visible for k in self.kinds]
        return any(hits) if self.mode == "any" else all(hits)


@dataclass(frozen=True, kw_only=True)
class Outcome:
    """The result of one walk (plain Python; `to_task_inference` makes the Drake value)."""

    key: str            # leaf key: a scene key such as "pick_tomato", or the unknown key
    label: str          # task label, "" for unknown
    confidence: float
    trace: tuple[tuple[str, str, float], ...]
    latency_ms: float

    def to_task_inference(self, source: str) -> TaskInference:
        return TaskInference(label=self.label, confidence=self.confidence, trace=self.trace,
                             latency_ms=self.latency_ms, source=source)


class QuestionTree:
    def __init__(self, *, root: str, unknown: str, labels: dict[str, str], nodes: dict[str, Node],
                 source: str = ""):
        self.root, self.unknown, self.labels, self.nodes, self.source = root, unknown, labels, nodes, source
        self._check()

    # ------------------------------------------------------------------ loading

    @classmethod
    def load(cls, path: Path | str = G1_TREE) -> "QuestionTree":
        path = Path(path)
        try:
            raw = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as e:
            raise UserError(f"{path}: {' '.join(str(e).split())}") from None
        if not isinstance(raw, dict):
            raise UserError(f"{path}: expected a mapping with root, unknown, labels, nodes")
        for key in ("root", "unknown", "labels", "nodes"):
            if key not in raw:
                raise UserError(f"{path}: missing field {key!r}")
        nodes = {}
        for key, n in (raw["nodes"] or {}).items():
            if not isinstance(n, dict):
                raise UserError(f"{path}: nodes.{key}: expected a mapping")
            for f in ("question", "if_yes", "if_no"):
                if not isinstance(n.get(f), str) or not n.get(f):
                    raise UserError(f"{path}: nodes.{key}.{f}: required text")
            cond = n.get("yes_if")
            if (not isinstance(cond, dict) or len(cond) != 1 or next(iter(cond)) not in ("any", "all")
                    or not isinstance(next(iter(cond.values())), list) or not next(iter(cond.values()))
                    or not all(isinstance(k, str) and k for k in next(iter(cond.values())))):
                raise UserError(f"{path}: nodes.{key}.yes_if: expected {{any: [KIND, ...]}} or {{all: [KIND, ...]}}")
            (mode, kinds), = cond.items()
            nodes[key] = Node(key=key, question=" ".join(n["question"].split()), yes=n["if_yes"], no=n["if_no"],
                              mode=mode, kinds=tuple(kinds))
        return cls(root=raw["root"], unknown=raw["unknown"], labels=dict(raw["labels"]), nodes=nodes,
                   source=str(path))

    def _check(self) -> None:
        where = self.source or "question tree"
        if self.root not in self.nodes:
            raise UserError(f"{where}: root: {self.root!r} is not a node")
        leaves = set(self.labels) | {self.unknown}
        for n in self.nodes.values():
            for f in ("yes", "no"):
                target = getattr(n, f)
                if target not in self.nodes and target not in leaves:
                    raise UserError(f"{where}: nodes.{n.key}.if_{f}: {target!r} is neither a node nor a leaf")
        # Every node reachable, no cycles, every label reachable.
        seen, stack, reached = set(), [(self.root, ())], set()
        while stack:
            key, path = stack.pop()
            if key in path:
                raise UserError(f"{where}: cycle through {key!r}")
            if key in leaves:
                reached.add(key)
                continue
            seen.add(key)
            n = self.nodes[key]
            stack += [(n.yes, path + (key,)), (n.no, path + (key,))]
        if set(self.nodes) - seen:
            raise UserError(f"{where}: unreachable nodes {sorted(set(self.nodes) - seen)}")
        if set(self.labels) - reached:
            raise UserError(f"{where}: labels never reached {sorted(set(self.labels) - reached)}")

    # ------------------------------------------------------------------ data

    @property
    def questions(self) -> list[str]:
        """Every question, in node order (the order of the model's question table)."""
        return [n.question for n in self.nodes.values()]

    @property
    def kinds(self) -> set[str]:
        """Every object kind the questions are about."""
        return {k for n in self.nodes.values() for k in n.kinds}

    def answers_for(self, visible) -> list[bool]:
        """Ground-truth answer to every question (node order) for the set of visible kinds."""
        visible = set(visible)
        return [n.truth(visible) for n in self.nodes.values()]

    def path_for(self, visible) -> list[str]:
        """The nodes the ground-truth answers visit, root first."""
        answers = dict(zip(self.nodes, self.answers_for(visible)))
        key, out = self.root, []
        while key in self.nodes:
            out.append(key)
            key = self.nodes[key].yes if answers[key] else self.nodes[key].no
        return out

    def leaf_for(self, visible) -> str:
        """The leaf the ground-truth answers lead to for the set of visible kinds."""
        n = self.nodes[self.path_for(visible)[-1]]
        return n.yes if n.truth(set(visible)) else n.no

    # ------------------------------------------------------------------ the walk

    def walk(self, p_yes: dict[str, float] | None = None, ask=None) -> tuple[str, tuple, float]:
        """(leaf, trace, confidence) from answer probabilities by node key, or from a
        callable ask(question) -> (yes, p_yes) asked along the path."""
        key, trace, confidence = self.root, [], 1.0
        while key in self.nodes:
            n = self.nodes[key]
            if p_yes is not None:
                p = float(p_yes[key])
                yes = p >= 0.5
            else:
                yes, p = ask(n.question)
                yes, p = bool(yes), float(p)
            p_answer = p if yes else 1.0 - p
            trace.append((n.question, "yes" if yes else "no", round(p_answer, 6)))
            confidence *= p_answer
            key = n.yes if yes else n.no
        return key, tuple(trace), float(confidence)

    def classify(self, backend, image: np.ndarray) -> Outcome:
        t0 = time.perf_counter()
        if getattr(backend, "batched", False):
            answers = backend.ask_many(image, self.questions)
            leaf, trace, conf = self.walk(p_yes={k: a[1] for k, a in zip(self.nodes, answers)})
        else:
            leaf, trace, conf = self.walk(ask=lambda q: backend.ask(image, q))
        latency = 1e3 * (time.perf_counter() - t0)
        if leaf == self.unknown:
            return Outcome(key=leaf, label="", confidence=0.0, trace=trace, latency_ms=latency)
        return Outcome(key=leaf, label=self.labels[leaf], confidence=conf, trace=trace, latency_ms=latency)


_cache: dict[str, QuestionTree] = {}


def load_tree(path: Path | str = G1_TREE) -> QuestionTree:
    key = str(Path(path).resolve())
    if key not in _cache:
        _cache[key] = QuestionTree.load(path)
    return _cache[key]
