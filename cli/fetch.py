"""`app.py export-owmm` and `app.py train-agent`: the Fetch's OWMM data and agent.

    export-owmm --episodes N --split SPLIT --out DIR [--offset K] [--scenario NAME] [--workers W]
        the kinematic expert's decision points (diagrams/fetch/kinematic_episode.py, no physics)
        as OWMM-Agent fine-tuning data (InternVL conversation jsonl, nine full-size images per
        sample, frames shuffled per sample as in `app.py dataset fetch`)
    train-agent --data DIR [DIR ...] (--val DIR [DIR ...] | --holdout FRACTION)
                [--epochs N] [--batch B] [--lr LR] [--seed S] [--threads T]
                [--out FILE] [--card FILE] [--max-hours H]
        trains the embedded OWMM agent (vlm/fetch/train_agent.py) on the decision datasets of
        `app.py dataset fetch` (vlm/fetch/dataset.py); logs per-epoch train / held-out losses
        and held-out accuracies, and writes, only at the end, the weights (default
        models/fetch/owmm_embedded.safetensors) and the model card (default
        models/fetch/OWMM_MODEL_CARD.md). Prints one summary line.
"""
from __future__ import annotations

from pathlib import Path

from cli.vlm import check_training_args
from common.errors import UserError
from common.options import check_float, check_int


def _export_handler(args) -> int:
    from diagrams.fetch.dataset import check_seeds, export_owmm

    check_seeds(args.split, args.episodes, args.offset)  # one-line errors for split and range
    check_int(args.workers, "--workers", lo=1, hi=64)
    export_owmm(episodes=args.episodes, split=args.split, out=Path(args.out), scenario_name=args.scenario,
                offset=args.offset, workers=args.workers)
    return 0


def register(subparsers) -> None:
    _register_export(subparsers)
    _register_train_agent(subparsers)


def _register_export(subparsers) -> None:
    p = subparsers.add_parser("export-owmm", help="write the Fetch kinematic expert's decisions as OWMM-Agent jsonl")
    p.add_argument("--episodes", type=int, default=10, help="number of episodes (seeds of the split)")
    p.add_argument("--split", default="train", help="train (default), val, test or test_unseen")
    p.add_argument("--offset", type=int, default=0, help="skip this many seeds of the split")
    p.add_argument("--scenario", default="pick_place", help="fetch scenario whose settings to use")
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes (default 1)")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=_export_handler)


def _register_train_agent(subparsers) -> None:
    p = subparsers.add_parser("train-agent", help="train the Fetch's embedded OWMM agent (writes models/fetch/)")
    p.add_argument("--data", nargs="+", required=True, metavar="DIR", help="training dataset directories")
    p.add_argument("--val", nargs="+", metavar="DIR", help="held-out dataset directories")
    p.add_argument("--holdout", type=float, metavar="FRACTION",
                   help="instead of --val: hold out this fraction of the --data episodes (the highest seeds)")
    p.add_argument("--epochs", type=int, default=12)
    p.add_argument("--batch", type=int, default=64, help="decisions per batch")
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2, help="torch threads (at most 2 on this machine)")
    p.add_argument("--out", metavar="FILE", help="weights file (default models/fetch/owmm_embedded.safetensors)")
    p.add_argument("--card", metavar="FILE", help="model card (default models/fetch/OWMM_MODEL_CARD.md)")
    p.add_argument("--max-hours", type=float, metavar="H",
                   help="stop training after this long (then evaluate and write)")
    p.set_defaults(func=cmd_train_agent)


def _command(args) -> str:
    """The train-agent command line that reproduces this training (defaults spelled out)."""
    parts = ["python app.py train-agent", "--data", *args.data]
    parts += ["--val", *args.val] if args.val else ["--holdout", str(args.holdout)]
    parts += ["--epochs", str(args.epochs), "--batch", str(args.batch), "--lr", str(args.lr), "--seed", str(args.seed),
              "--threads", str(min(2, args.threads))]
    if args.max_hours is not None:
        parts += ["--max-hours", str(args.max_hours)]
    return " ".join(parts)


def cmd_train_agent(args) -> int:
    from vlm.fetch.embedded_agent import CARD, WEIGHTS
    from vlm.fetch.train_agent import train

    check_training_args(args)
    check_float(args.max_hours, "--max-hours", lo=0.0, hi=1000.0, lo_open=True)
    check_float(args.holdout, "--holdout", lo=0.0, hi=0.9, lo_open=True)
    if bool(args.val) == (args.holdout is not None):
        raise UserError("train-agent: give exactly one of --val DIR or --holdout FRACTION")
    out = Path(args.out) if args.out else WEIGHTS
    meta = train(data=[Path(d) for d in args.data], val=[Path(d) for d in args.val] if args.val else None,
                 holdout=args.holdout, epochs=args.epochs, batch=args.batch, lr=args.lr, seed=args.seed,
                 threads=min(2, args.threads), out=out, card=Path(args.card) if args.card else CARD,
                 max_hours=args.max_hours, command=_command(args))
    v = meta["val_metrics"]

    def pct(x):
        return "n/a" if x is None else f"{100 * x:.1f} %"

    ce = "n/a" if v["box_centre_error"] is None else f"{v['box_centre_error']:.0f}"
    iou = "n/a" if v["box_iou"] is None else f"{v['box_iou']:.3f}"
    print(f"trained in {meta['train_seconds'] / 60:.1f} min (best epoch {meta['best_epoch']}); held-out: action "
          f"{pct(v['action_accuracy'])}, frame {pct(v['frame_accuracy'])}, box IoU {iou}, centre error {ce}, "
          f"decision {pct(v['decision_accuracy'])}; wrote {out}")
    return 0
