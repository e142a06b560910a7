"""`app.py calibrate NAME`: sweep K, D around a G1 scenario's database entry in simulation
(diagrams/g1/calibrate.py: calibrate, on eval's runner) and print the ranked settings;
`--write-database` writes the winner into the database with its provenance."""
from __future__ import annotations

import sys
from pathlib import Path

from common.errors import UserError
from common.options import check_duration, check_int
from diagrams.g1.calibrate import calibrate, success_text, write, write_database
from diagrams.runs import parse_seeds
from rag.schema import IMPEDANCE_PATH
from scenarios.catalog import resolve
from scenarios.g1.schema import load_scenario_file


def _scales(text: str, flag: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise UserError(f"{flag}: expected comma-separated numbers, got {text!r}") from None
    if not values or any(not (0 < v <= 100) for v in values):  # (also refuses nan and inf)
        raise UserError(f"{flag}: scales must be in (0, 100], got {text!r}")
    if len(set(values)) != len(values):
        raise UserError(f"{flag}: a scale is named twice in {text!r}")
    return values


def cmd_calibrate(args) -> int:
    ref = resolve(args.name)
    if ref.robot != "g1":
        raise UserError("calibrate: only G1 scenarios have impedance gains")
    check_int(args.workers, "--workers", lo=1, hi=256)
    check_duration(args.duration)
    scenario = load_scenario_file(ref.path)
    seeds = parse_seeds(args.seeds) if args.seeds else list(range(scenario.seed, scenario.seed + 5))
    if len(seeds) < 5 and args.write_database:
        raise UserError(f"--write-database needs >= 5 seeds (got {len(seeds)}): a winner over fewer is noise")
    database = Path(args.database or IMPEDANCE_PATH)
    stem = ref.path.stem
    report = Path(args.report or f"out/calibration/{stem}_runs.json")
    command = ["app.py", *sys.argv[1:]]
    result = calibrate(ref.name, scenario, k_scales=_scales(args.k_scales, "--k-scales"),
                       d_scales=_scales(args.d_scales, "--d-scales"), seeds=seeds, database=database,
                       duration=args.duration, workers=args.workers, engine="ray" if args.ray else "process",
                       ray_address=args.ray or "local", report=report, resume=args.resume, command=command)
    out = Path(args.out or f"out/calibration/{stem}.json")
    write(result, out)
    for e in result["results"]:
        print(f"K x{e['k_scale']:g} D x{e['d_scale']:g}: success {success_text(e, len(seeds))}, peak contact "
              f"{e['max_contact_force']:.1f} N, mean |z err| {e['mean_abs_z_err'] * 100:.2f} cm"
              + (f"; {'; '.join(e['failures'])}" if e["failures"] else ""))
    w = result["results"][0]
    print(f"winner K x{w['k_scale']:g} D x{w['d_scale']:g} {w['gains']}; wrote {out} (runs: {report})")
    if args.write_database:
        print(write_database(result, database, command=command))
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("calibrate",
                              help="sweep K, D in simulation (on eval's runner); write the winner to the database")
    p.add_argument("name", help="a G1 scenario (its ground-truth entry is swept)")
    p.add_argument("--k-scales", default="0.5,1,2", help="multipliers of the entry's K (default %(default)s)")
    p.add_argument("--d-scales", default="0.5,1,2", help="multipliers of the entry's D (default %(default)s)")
    p.add_argument("--seeds", help="A:B, A,B,C (default: the scenario's seed and the next 4)")
    p.add_argument("--duration", type=float, help="simulated seconds per run (default: the scenario's)")
    p.add_argument("--workers", type=int, default=1, help="parallel workers (default %(default)s)")
    p.add_argument("--ray", metavar="ADDRESS|local", help="run on Ray (see `eval`)")
    p.add_argument("--resume", action="store_true", help="skip the runs already in --report")
    p.add_argument("--report", metavar="FILE.json",
                   help="the runs (eval report; default out/calibration/NAME_runs.json)")
    p.add_argument("--out", metavar="FILE.json", help="the ranked settings (default out/calibration/NAME.json)")
    p.add_argument("--database", metavar="FILE.json", help="impedance database (default databases/impedance.json)")
    p.add_argument("--write-database", action="store_true",
                   help="write the winner (or, for a paper entry, the sweep's scores) into the database")
    p.set_defaults(func=cmd_calibrate)
