"""`app.py dataset [g1|fetch]`: training data for either robot.

    dataset [g1] --n N --seed S --out DIR [--recipe NAME] [--full] [--render-scale F]
        G1 head-camera renders + ground-truth answers (vlm/g1/dataset.py; cli/vlm.py: cmd_dataset)
    dataset fetch --episodes N [--split train|val|test|test_unseen] [--offset K] [--workers W]
                  [--scenario NAME] --out DIR
        Fetch decision samples from the kinematic expert (diagrams/fetch/dataset.py) in the
        vlm/fetch/dataset.py format

The robot defaults to g1, so `dataset --n ... --seed ... --out ...` works as before. Options of
the other robot are a one-line error, as are bad values (split, episode range, workers).
"""
from __future__ import annotations

import argparse

from common.errors import UserError

# Options that only one robot reads: flag -> attribute (None when not given).
G1_ONLY = {"--n": "n", "--seed": "seed", "--recipe": "recipe", "--full": "full", "--render-scale": "render_scale"}
FETCH_ONLY = {"--episodes": "episodes", "--split": "split", "--offset": "offset", "--workers": "workers",
              "--scenario": "scenario"}
G1_DEFAULTS = {"recipe": "in_distribution", "full": False, "render_scale": 1.0}
FETCH_DEFAULTS = {"split": "train", "offset": 0, "workers": 2, "scenario": "pick_place"}


def register(subparsers) -> None:
    p = subparsers.add_parser("dataset", help="training data: G1 head-camera renders (default) or Fetch decisions",
                              description=__doc__.split("\n\n")[1],
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("robot", nargs="?", default="g1", metavar="{g1,fetch}", help="whose data (default g1)")
    p.add_argument("--out", required=True, metavar="DIR")
    g = p.add_argument_group("g1")
    g.add_argument("--n", type=int, help="number of images (one per seed)")
    g.add_argument("--seed", type=int, help="first seed (see vlm/g1/seeds.py for the split ranges)")
    g.add_argument("--recipe", help="how scenes are composed (vlm/g1/compose.py RECIPES; default in_distribution, "
                                    "the training mixture)")
    g.add_argument("--full", action="store_true", default=None, help="also keep the full-size renders in DIR/full/")
    g.add_argument("--render-scale", type=float,
                   help="render at this fraction of the station camera's 640 x 480 (default 1; 0.5 is ~2x "
                        "faster, the model input is 160 x 120 either way)")
    f = p.add_argument_group("fetch")
    f.add_argument("--episodes", type=int, help="number of episodes (seeds of the split)")
    f.add_argument("--split", help="train (default), val, test or test_unseen")
    f.add_argument("--offset", type=int, help="skip this many seeds of the split (default 0)")
    f.add_argument("--workers", type=int, help="parallel worker processes (default 2)")
    f.add_argument("--scenario", help="fetch scenario whose settings to use (default pick_place)")
    p.set_defaults(func=cmd_dataset)


def cmd_dataset(args) -> int:
    if args.robot not in ("g1", "fetch"):
        raise UserError(f"dataset: robot {args.robot!r} is not g1 or fetch")
    other = FETCH_ONLY if args.robot == "g1" else G1_ONLY
    given = [flag for flag, attr in other.items() if getattr(args, attr, None) is not None]
    if given:
        raise UserError(f"dataset {args.robot}: {', '.join(given)} {'does' if len(given) == 1 else 'do'} "
                        f"not apply to the {'G1' if args.robot == 'g1' else 'Fetch'}")
    if args.robot == "g1":
        from cli.vlm import cmd_dataset as g1

        for key, value in G1_DEFAULTS.items():
            if getattr(args, key) is None:
                setattr(args, key, value)
        for flag in ("--n", "--seed"):
            if getattr(args, flag[2:]) is None:
                raise UserError(f"dataset g1: {flag} is required")
        return g1(args)
    from diagrams.fetch.dataset import cmd_dataset_fetch

    for key, value in FETCH_DEFAULTS.items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    return cmd_dataset_fetch(args)
