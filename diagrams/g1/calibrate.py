"""Gains by simulated experiment: sweep K, D around a database entry's values, score each
setting by the plant-measured outcomes over several seeds (through `app.py eval`'s runner,
on a process pool or Ray), and write the winner into the database with its provenance.
This automates what the paper did by hand on the real robot.

Ranking (documented, deterministic; `rank`): the highest success rate over the seeds;
among those settings, median peak true contact forces at the hand (plant rate) within
10 % + 0.2 N of the gentlest count as equal, and of those the setting nearest the entry's
own values (scale 1, 1) wins: an entry moves only for a clearly gentler or more reliable
setting.

Writing (`write_database`): an entry whose provenance is the paper's table keeps the
paper's values unless the sweep shows they fail (their success rate is below the
winner's); the sweep's scores are recorded in either case (`provenance.simulated_sweep`).
Any other entry (assumed, or swept before) takes the winner, `provenance.source` becomes
"simulated sweep".
"""
from __future__ import annotations

import datetime
import itertools
import json
import logging
import math
import statistics
from pathlib import Path

from common.envelope import D_MAX, K_MAX
from common.errors import UserError
from common.evaluation import evaluate
from common.jsonio import to_jsonable, write_json
from common.stats import mcnemar, rate
from diagrams.g1.spec import G1RunSpec
from diagrams.runs import describe, run_row
from scenarios.g1.outcomes import active_arms

log = logging.getLogger(__name__)

RANKING = ("highest success rate; among those, median peak true contact forces (plant rate) within 10 % + 0.2 N "
           "of the gentlest count as equal and the setting nearest the entry's values wins")
# (relative, absolute [N]): peak forces this close to the gentlest setting's are "as gentle".
FORCE_TOLERANCE = (0.10, 0.2)


def entry_gains(impedance_id: str, database: Path) -> dict:
    """{arm: {"K": [..], "D": [..]}} of the entry `impedance_id` in `database`."""
    data = json.loads(Path(database).read_text())
    for entry in data["entries"]:
        if entry["id"] == impedance_id:
            return {side: {"K": list(v["K"]), "D": list(v["D"])} for side, v in entry["arms"].items()}
    raise UserError(f"{database}: no impedance entry {impedance_id!r}")


def scaled(gains: dict, arms: list[str], k_scale: float, d_scale: float) -> dict:
    """The gains of `arms` multiplied (within the safety envelope), rounded to 3 digits."""
    return {side: {"K": [round(min(K_MAX, k * k_scale), 3) for k in gains[side]["K"]],
                   "D": [round(min(D_MAX, d * d_scale), 3) for d in gains[side]["D"]]} for side in arms}


def gains_flags(gains: dict) -> list[str]:
    """`--gains` texts ([ARM:]Kx/Ky/Kz,Dx/Dy/Dz) that pin `gains`."""
    return [f"{side}:{'/'.join(f'{k:g}' for k in g['K'])},{'/'.join(f'{d:g}' for d in g['D'])}"
            for side, g in gains.items()]


def _median(values) -> float:
    values = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return statistics.median(values) if values else float("nan")


def score(runs: list[dict]) -> dict:
    """Success rate (and each seed's success, for paired comparisons), median peak contact
    force and mean |z error| of a setting's runs."""
    return {
        "success_rate": sum(bool(r.get("success")) for r in runs) / len(runs),
        "seed_success": {str(r.get("seed")): bool(r.get("success")) for r in runs},
        "max_contact_force": _median(r.get("max_contact_force") for r in runs),
        "mean_abs_z_err": _median(r.get("mean_abs_z_err") for r in runs),
        "failures": sorted({c["reason"] for r in runs for c in r.get("outcomes", []) if not c.get("passed")}
                           | {r["runner_error"] for r in runs if r.get("runner_error")}),
    }


def calibrate(name: str, scenario, *, k_scales, d_scales, seeds: list[int], database: Path,
              duration: float | None = None, workers: int = 1, engine: str = "process",
              ray_address: str = "local", report: Path | None = None, resume: bool = False,
              command: list[str] | None = None) -> dict:
    """Sweeps K, D scales on scenario `name` (loaded as `scenario`); each setting runs
    every seed with the scene's ground-truth label pinned and the active arms' gains pinned.
    `report` keeps the eval report (resumable)."""
    arms = active_arms(scenario)
    impedance_id = scenario.ground_truth.impedance_id
    around = entry_gains(impedance_id, database)
    grid = list(itertools.product(k_scales, d_scales))
    settings = {(k, d): scaled(around, arms, k, d) for k, d in grid}
    specs = [G1RunSpec(scenario=name, seed=seed, pin_label=True, gains=gains_flags(settings[kd]),
                       duration=duration).as_dict() for kd in grid for seed in seeds]
    result = evaluate(specs, run_row, workers=workers, engine=engine, ray_address=ray_address, out=report,
                      resume=resume, command=command, describe=describe)
    results = []
    for k, d in grid:
        flags = gains_flags(settings[(k, d)])
        runs = [r for r in result["runs"] if r["spec"].get("gains") == flags]
        results.append({"k_scale": k, "d_scale": d, "gains": settings[(k, d)], **score(runs)})
    results = rank(results)
    winner = results[0]
    return {
        "scenario": name, "impedance_id": impedance_id, "arms": arms, "winner": winner["gains"],
        "grid": {"k_scales": list(k_scales), "d_scales": list(d_scales), "around": around},
        "seeds": list(seeds), "ranking": RANKING, "engine": result["engine"],
        "results": results,  # ranked, best first
    }


def rank(results: list[dict]) -> list[dict]:
    """The settings best first (RANKING): the highest success rate; among those, the peak
    forces within FORCE_TOLERANCE of the gentlest count as equal (a 0.1 N difference over 5
    seeds is noise, not a reason to move an entry), and of those the setting nearest the
    entry's own values (|log k| + |log d|) wins, then the gentler, then the smaller |z error|.
    The rest follow by success rate, peak force, |z error|."""
    def distance(e):
        return abs(math.log(e["k_scale"])) + abs(math.log(e["d_scale"]))

    def plain(e):
        return (-e["success_rate"], _nan_last(e["max_contact_force"]), _nan_last(e["mean_abs_z_err"]), distance(e))

    ordered = sorted(results, key=plain)
    if not ordered:
        return ordered
    top = [e for e in ordered if e["success_rate"] == ordered[0]["success_rate"]]
    gentlest = _nan_last(top[0]["max_contact_force"])
    near = [e for e in top
            if _nan_last(e["max_contact_force"]) <= gentlest * (1 + FORCE_TOLERANCE[0]) + FORCE_TOLERANCE[1]]
    best = min(near, key=lambda e: (distance(e), _nan_last(e["max_contact_force"]), _nan_last(e["mean_abs_z_err"])))
    return [best] + [e for e in ordered if e is not best]


def _nan_last(x: float) -> float:
    return float("inf") if x is None or math.isnan(x) else x


def success_text(e: dict, n: int) -> str:
    """A setting's success over its n seeds as k/n with the Wilson 95 % interval."""
    return rate(round(e["success_rate"] * n), n)


def paired_text(a: dict, b: dict) -> str:
    """"; paired exact McNemar p = ..." for two settings' per-seed successes on the same
    seeds ("" when the scores do not have them)."""
    sa, sb = a.get("seed_success"), b.get("seed_success")
    if not sa or not sb or set(sa) != set(sb):
        return ""
    seeds = sorted(sa)
    return f"; paired exact McNemar p = {mcnemar([sa[k] for k in seeds], [sb[k] for k in seeds]).p_value:.2g}"


def own_values(result: dict) -> dict | None:
    """The scores of the entry's own values (scale 1, 1), if the grid has them."""
    return next((e for e in result["results"] if e["k_scale"] == 1 and e["d_scale"] == 1), None)


def write_database(result: dict, database: Path, *, command: list[str] | None = None) -> str:
    """Writes the sweep into the entry (see the module docstring); returns what was done,
    in one sentence."""
    from rag.schema import format_database

    data = json.loads(Path(database).read_text())
    entry = next(e for e in data["entries"] if e["id"] == result["impedance_id"])
    winner = result["results"][0]
    own = own_values(result)
    brief = lambda e: {k: e[k] for k in ("k_scale", "d_scale", "gains", "success_rate", "max_contact_force",  # noqa: E731
                                          "mean_abs_z_err", "failures")}
    sweep = {
        "source": "simulated sweep (app.py calibrate)", "scenario": result["scenario"],
        "date": datetime.date.today().isoformat(), "command": " ".join(command or []),
        "grid": result["grid"], "seeds": result["seeds"], "ranking": result["ranking"],
        "scores": [brief(e) for e in result["results"]],
    }
    prov = dict(entry["provenance"])
    prov.pop("simulated_sweep", None)
    paper = prov.get("source") == "paper table"
    n = len(result["seeds"])
    if paper and own is not None and own["success_rate"] >= winner["success_rate"]:
        sweep["decision"] = (f"kept the paper's values: they meet the checks in {success_text(own, n)} of the seeds, "
                             f"as the best setting does")
        prov["simulated_sweep"] = sweep
        what = f"{entry['id']}: {sweep['decision']}"
    else:
        previous = {side: {"K": v["K"], "D": v["D"]} for side, v in entry["arms"].items()}
        for side, g in winner["gains"].items():
            entry["arms"][side] = {"K": g["K"], "D": g["D"]}
        own_text = success_text(own, n) if own is not None else "not in the grid"
        if winner is own:
            sweep["decision"] = (f"confirmed {previous}: the entry's own values are the sweep's best "
                                 f"(success {own_text})")
        else:
            sweep["decision"] = (f"replaced {previous} (success {own_text}) by the winner K x{winner['k_scale']:g}, "
                                 f"D x{winner['d_scale']:g} (success {success_text(winner, n)}"
                                 f"{paired_text(winner, own) if own is not None else ''})")
        if paper:
            prov = {"source": "simulated sweep", "paper_values": previous, "paper_reference": prov.get("reference", ""),
                    "note": "the paper's values failed in simulation more often than the sweep's winner",
                    "simulated_sweep": sweep}
        else:
            prov = {"source": "simulated sweep", "before": {"values": previous, "provenance": prov},
                    "simulated_sweep": sweep}
        what = f"{entry['id']}: {sweep['decision']}"
    entry["provenance"] = prov
    Path(database).write_text(format_database(to_jsonable(data)[0]))
    return what


def write(result: dict, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json(out, result)
