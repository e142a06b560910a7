"""Command-line entry points of the Fetch home station.

- `list_scenarios() -> list[str]`: the `fetch/...` scenario names (scenarios/fetch/*.yaml),
  for `app.py list`.
- `run_fetch(name, args) -> int`: runs one episode of scenario `fetch/NAME` (dispatched by
  `app.py run fetch/NAME`). Reads from `args` (all optional): `agent` ("expert" | "replay"),
  `seed` (int), `record` (output directory; default out/fetch/NAME_SEED), `max_steps` (int).
  Writes summary.json, steps.jsonl, frames/, ego/ and recording.html (Meshcat, also when the
  run fails part-way). Returns 0 on strict success, 1 when the task failed.
- `export-owmm` (registered here): the kinematic expert's decision points
  (diagrams/fetch/kinematic_episode.py, no physics) as OWMM-Agent fine-tuning data
  (InternVL conversation jsonl, nine full-size images per sample, frames shuffled per
  sample as in `app.py dataset fetch`).
"""
from __future__ import annotations

import logging
from pathlib import Path

from common.errors import UserError
from common.options import check_int
from common.paths import REPO
from scenarios.fetch.homes import scenario_episode

ROOT = REPO
log = logging.getLogger("fetch")


def run_fetch(name, args) -> int:
    """Runs one episode of `name` (fetch/NAME, a YAML file's path, or a resolved
    scenarios.catalog.ScenarioRef); see the module docstring for what is read from `args`."""
    from diagrams.fetch.run import run_episode
    from scenarios.catalog import resolve
    from scenarios.fetch.schema import load_scenario

    ref = resolve(name) if isinstance(name, str) else name
    path = ref.path
    overrides = {}
    for key in ("agent", "seed", "max_steps"):
        value = getattr(args, key, None)
        if value is not None:
            overrides[key] = value
    scenario = load_scenario(path, overrides=overrides)
    if scenario.layout == "single_table" and getattr(args, "seed", None) is not None:
        raise UserError(f"{ref.name}: --seed does not apply (layout single_table is one fixed room)")
    stem = path.stem
    episode = scenario_episode(scenario, scenario.seed)
    out = getattr(args, "record", None)
    out_dir = Path(out) if out else ROOT / "out" / "fetch" / f"{stem}_{episode.seed}"
    log.info("%s seed %d: %s", ref.name, episode.seed, episode.instruction)
    summary = run_episode(episode=episode, scenario=scenario, out_dir=out_dir, record=True)
    print(f"{ref.name} seed {episode.seed}: strict={summary['success_strict']} "
          f"lenient={summary['success_lenient']} steps={summary['steps']} "
          f"sim={summary['sim_time']:.1f}s rtf={summary['real_time_factor']} -> {out_dir}")
    return 0 if summary["success_strict"] else 1


# ----------------------------------------------------------------------------------------------
def export_owmm(*, episodes: int, split: str, out: Path, scenario_name: str = "pick_place", offset: int = 0,
                workers: int = 1) -> dict:
    """OUT/owmm_<split>.jsonl from the kinematic expert (diagrams/fetch/dataset.py:
    export_owmm): one InternVL sample per decision of the completed episodes, nine images
    each (the scene frames in the sample's own order, then the head view), PNGs in
    OUT/images/<seed>/."""
    from diagrams.fetch.dataset import export_owmm as export

    return export(episodes=episodes, split=split, out=out, scenario_name=scenario_name, offset=offset,
                  workers=workers)


def _export_handler(args) -> int:
    from diagrams.fetch.dataset import check_seeds

    check_seeds(args.split, args.episodes, args.offset)  # one-line errors for split and range
    check_int(args.workers, "--workers", lo=1, hi=64)
    export_owmm(episodes=args.episodes, split=args.split, out=Path(args.out), scenario_name=args.scenario,
                offset=args.offset, workers=args.workers)
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("export-owmm", help="write the Fetch kinematic expert's decisions as OWMM-Agent jsonl")
    p.add_argument("--episodes", type=int, default=10, help="number of episodes (seeds of the split)")
    p.add_argument("--split", default="train", help="train (default), val, test or test_unseen")
    p.add_argument("--offset", type=int, default=0, help="skip this many seeds of the split")
    p.add_argument("--scenario", default="pick_place", help="fetch scenario whose settings to use")
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes (default 1)")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=_export_handler)
