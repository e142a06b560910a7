"""Gains by simulated experiment: sweep K, D around the database's (the paper's) values,
score each setting by the plant-measured outcomes over several seeds, keep the winner
with its provenance. This automates what the paper did by hand on the real robot.

Ranking (documented, deterministic): highest success rate over the seeds; ties broken by
the smallest median peak true contact normal force at the hand (the gentlest setting that
still succeeds), then by the smallest median mean |z error|.
"""
from __future__ import annotations

import itertools
import logging
import statistics
from dataclasses import replace
from pathlib import Path

from common.envelope import D_MAX, K_MAX
from common.jsonio import write_json
from diagrams.g1.pipeline import ParameterSource
from diagrams.g1.run import run_instance
from scenarios.g1.outcomes import active_arms
from scenarios.g1.schema import load_scenario, sample_instance, with_overrides

log = logging.getLogger(__name__)


def scaled_pins(k_scale: float, d_scale: float, arms: list[str]):
    """Multiplies the retrieved K and D of `arms` (keeps a bimanual task's asymmetry)."""
    def pins(p):
        for side in arms:
            a = p.arm(side)
            a = replace(a, K=tuple(min(K_MAX, k * k_scale) for k in a.K),
                        D=tuple(min(D_MAX, d * d_scale) for d in a.D))
            p = replace(p, **{side: a})
        return p
    return pins


def calibrate(name: str, *, k_scales, d_scales, seeds: int, duration: float | None = None,
              progress=print, scenario=None) -> dict:
    """Sweeps K, D scales on scenario `name` (g1/NAME; or `scenario`, already loaded, e.g.
    from a user's file, with `name` its label in the results)."""
    scenario = scenario if scenario is not None else load_scenario(name)
    if duration is not None:
        scenario = with_overrides(scenario, duration=duration)
    arms = active_arms(scenario)
    label = scenario.ground_truth.task_label
    results = []
    for k_scale, d_scale in itertools.product(k_scales, d_scales):
        runs = []
        for k in range(seeds):
            source = ParameterSource(label=label, pins=scaled_pins(k_scale, d_scale, arms))
            s = run_instance(sample_instance(scenario, scenario.seed + k), source=source, name=name).summary
            runs.append(s)
        gains = {side: {"K": runs[0]["control_parameters"][side]["K"], "D": runs[0]["control_parameters"][side]["D"]}
                 for side in arms}
        entry = {
            "k_scale": k_scale, "d_scale": d_scale, "gains": gains,
            "success_rate": sum(r["success"] for r in runs) / len(runs),
            "max_contact_force": statistics.median(r.get("max_contact_force", float("nan")) for r in runs),
            "mean_abs_z_err": statistics.median(r.get("mean_abs_z_err", float("nan")) for r in runs),
            "failures": sorted({c["reason"] for r in runs for c in r.get("outcomes", []) if not c["passed"]}),
        }
        results.append(entry)
        progress(f"K x{k_scale:g} D x{d_scale:g}: success {entry['success_rate']:.0%}, "
                 f"peak contact {entry['max_contact_force']:.1f} N, mean |z err| {entry['mean_abs_z_err'] * 100:.2f} cm")
    winner = sorted(results, key=lambda e: (-e["success_rate"], e["max_contact_force"], e["mean_abs_z_err"]))[0]
    return {
        "scenario": name, "impedance_id": scenario.ground_truth.impedance_id, "arms": arms,
        "winner": winner["gains"],
        "provenance": {
            "source": "simulated calibration (app.py calibrate)",
            "grid": {"k_scales": list(k_scales), "d_scales": list(d_scales),
                     "around": "the database entry retrieved for the scene's label"},
            "seeds": [scenario.seed + k for k in range(seeds)],
            "ranking": "success rate, then smallest peak true contact force, then smallest mean |z error|",
            "winner_scores": {k: winner[k] for k in ("success_rate", "max_contact_force", "mean_abs_z_err")},
        },
        "results": results,
    }


def write(result: dict, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json(out, result)
