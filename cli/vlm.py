"""`app.py dataset | train | perceive`: the G1 perception front end's commands.

    dataset [g1] --n N --seed S --out DIR rendered images + ground-truth answers (vlm/g1/dataset.py);
                                          the handler is `cmd_dataset` here, the command is
                                          registered by cli/datasets.py (with `dataset fetch`)
    train --data DIR [DIR ...] --val DIR [--init WEIGHTS] [--lr LR]
                                          trains the embedded model (vlm/train.py); --init
                                          fine-tunes existing weights (default LR then lower)
    perceive IMAGE [IMAGE ...] [--vlm embedded|hf:DIR] [--trust-remote-code]
        one JSON line per image, in order:
        {"image", "label", "trace", "confidence", "impedance": {"id", ...},
         "gripper": {"id", ...}, "latency_ms", "abstained"}

`perceive` runs the question tree on each image, then two-stage retrieval
(rag.retrieval) on the label. An `unknown` leaf (label "", confidence 0) or a label whose
confidence is below --min-confidence is not retrieved: impedance and gripper carry the
safe fallback (ids null, "abstained": true), exactly what RagSelector gives the
controller. `latency_ms` is perception + retrieval (both FAISS searches, margins,
abstention, K, D and angle) for that image; model loading and the start-up embedding of
the tree's labels and their stage-2 queries (`Retriever.warm`) are excluded. A corrupt
or unreadable image ends the command with one line naming it.
"""
from __future__ import annotations

import logging
import sys
import time
from pathlib import Path

from common.errors import UserError
from common.jsonio import dumps
from common.options import check_count, check_float, check_int, check_seed

log = logging.getLogger(__name__)



def register(subparsers) -> None:
    p = subparsers.add_parser("train", help="train the embedded yes/no VLM (writes models/vlm/)")
    p.add_argument("--data", nargs="+", required=True, metavar="DIR", help="training dataset directories")
    p.add_argument("--val", nargs="+", required=True, metavar="DIR", help="held-out dataset directories")
    p.add_argument("--epochs", type=int, default=14)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--lr", type=float, default=None,
                   help="peak learning rate of the one-cycle schedule (default 2e-3; 3e-4 with --init)")
    p.add_argument("--init", metavar="WEIGHTS",
                   help="fine-tune: start from these weights (a g1_embedded safetensors file) instead of random")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2, help="torch threads (at most 2 on this machine)")
    p.add_argument("--out", metavar="FILE", help="weights file (default models/vlm/g1_embedded.safetensors)")
    p.add_argument("--card", metavar="FILE", help="model card (default models/vlm/MODEL_CARD.md)")
    p.set_defaults(func=cmd_train)

    p = subparsers.add_parser("perceive", help="classify head-camera images and retrieve their parameters")
    p.add_argument("images", nargs="+", metavar="IMAGE", help="PNG or JPEG files, any size")
    p.add_argument("--vlm", default="embedded", metavar="SPEC", help="embedded (default) or hf:DIR")
    p.add_argument("--trust-remote-code", action="store_true",
                   help="allow the model directory's own code (needed for Molmo); off by default")
    p.add_argument("--weights", metavar="FILE", help="embedded weights (default models/vlm/g1_embedded.safetensors)")
    from vlm.classify import MIN_CONFIDENCE

    p.add_argument("--min-confidence", type=float, default=None,
                   help="labels below this confidence are not retrieved (default: the embedded model's "
                        f"threshold calibrated at training, else {MIN_CONFIDENCE})")
    p.set_defaults(func=cmd_perceive)


def cmd_dataset(args) -> int:
    from vlm.g1.dataset import generate

    check_count(args.n, "--n")
    check_seed(args.seed)
    check_seed(args.seed + args.n - 1, "--seed + --n - 1")
    from vlm.g1.compose import RECIPES

    if args.recipe not in RECIPES:
        raise UserError(f"--recipe: {args.recipe!r} is not one of {', '.join(sorted(RECIPES))}")
    check_float(args.render_scale, "--render-scale", lo=0.25, hi=1.0)
    m = generate(n=args.n, seed=args.seed, out=Path(args.out), recipe=args.recipe,
                 full=args.full, progress=sys.stderr.isatty(), image_scale=args.render_scale)
    print(f"wrote {args.n} images ({m['split']} seeds {m['first_seed']}..{m['last_seed']}) to {args.out}: "
          f"{1e3 * m['render_s_per_image']:.0f} ms per image")
    return 0


def check_training_args(args) -> None:
    """--epochs, --batch, --lr, --seed, --threads of a training command (train, train-agent)."""
    check_int(args.epochs, "--epochs", lo=1, hi=1000)
    check_int(args.batch, "--batch", lo=1, hi=4096)
    check_float(args.lr, "--lr", lo=0.0, hi=1.0, lo_open=True)
    check_seed(args.seed)
    check_int(args.threads, "--threads", lo=1, hi=64)


def cmd_train(args) -> int:
    from vlm.embedded import WEIGHTS
    from vlm.train import CARD, FINE_TUNE_LR, LR, train

    if args.lr is None:
        args.lr = FINE_TUNE_LR if args.init else LR
    check_training_args(args)
    init = Path(args.init) if args.init else None
    out = Path(args.out) if args.out else WEIGHTS
    if init is not None and out.resolve() == init.resolve():
        raise UserError(f"--out {out} is the --init file: write the fine-tuned weights elsewhere first")
    meta = train(data=[Path(d) for d in args.data], val=[Path(d) for d in args.val], epochs=args.epochs,
                 batch=args.batch, lr=args.lr, seed=args.seed, threads=min(2, args.threads),
                 out=out, card=Path(args.card) if args.card else CARD, init=init)
    v = meta["val"]

    def pct(m):
        return "n/a" if m["accuracy"] is None else f"{100 * m['accuracy']:.2f} %"

    print(f"trained in {meta['train_seconds'] / 60:.1f} min; held-out tree accuracy {pct(v['all'])} "
          f"(task clean {pct(v['task_clean'])}, occluded {pct(v['task_occluded'])}, no task {pct(v['no_task'])}, "
          f"synthetic {pct(v['synthetic'])}); min confidence {meta['min_confidence']}; wrote {out}"
          + (f" (fine-tuned from {init}: held-out {pct(meta['init']['val']['all'])} before)" if init else ""))
    return 0


def cmd_perceive(args) -> int:
    from vlm.classify import MIN_CONFIDENCE, perception_json
    from vlm.image import load_image

    if args.min_confidence is not None and not 0.0 <= args.min_confidence <= 1.0:
        raise UserError(f"--min-confidence must be in [0, 1], got {args.min_confidence}")
    # Read every image first: a bad file fails before any model is loaded.
    images = [(name, load_image(name)) for name in args.images]
    from rag.retrieval import default_retriever
    from vlm.classify import make_classifier

    classifier = make_classifier(args.vlm, trust_remote_code=args.trust_remote_code, weights=args.weights)
    if args.min_confidence is None:
        calibrated = getattr(classifier.backend, "min_confidence", None)
        args.min_confidence = MIN_CONFIDENCE if calibrated is None else calibrated
    retriever = default_retriever()
    # The tree's leaves are the only labels it can emit: embed them (and their stage-2
    # queries) once here, so each image pays only the searches (rag/retrieval.py, warm).
    retriever.warm(classifier.tree.labels.values())
    for name, rgb in images:
        t0 = time.perf_counter()
        outcome = classifier.classify(rgb)
        ms = 1e3 * (time.perf_counter() - t0)
        sys.stdout.write(dumps(perception_json(name, outcome, retriever, min_confidence=args.min_confidence,
                                               perceive_ms=ms)) + "\n")
        sys.stdout.flush()
    return 0
