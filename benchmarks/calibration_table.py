#!/usr/bin/env python3
"""The simulated sweeps recorded in the impedance database (app.py calibrate
--write-database), one row per entry: the values the entry holds, where they come from,
how its own values (scale 1, 1) and the sweep's best setting scored over the seeds, and
what the sweep decided.

    python benchmarks/calibration_table.py [--database databases/impedance.json]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from common.stats import rate
from rag.schema import IMPEDANCE_PATH


def gains_text(arms: dict) -> str:
    return ", ".join(f"{side[0].upper()} K {g['K'][2]:g} D {g['D'][2]:g}" for side, g in arms.items())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--database", type=Path, default=IMPEDANCE_PATH)
    args = ap.parse_args(argv)
    data = json.loads(args.database.read_text())
    print("| entry | holds | source | seeds | grid (K x, D x) "
          "| own values: checks met (Wilson 95 % interval), peak force [N] "
          "| best setting: checks met, peak force [N] | decision |")
    print("|---|---|---|---|---|---|---|---|")
    for e in data["entries"]:
        prov = e["provenance"]
        sweep = prov.get("simulated_sweep")
        if sweep is None:
            print(f"| {e['id']} | {gains_text(e['arms'])} | {prov['source']} | - | - | - | - | not swept |")
            continue
        scores = sweep["scores"]
        best = scores[0]
        own = next((s for s in scores if s["k_scale"] == 1 and s["d_scale"] == 1), None)
        n = len(sweep["seeds"])
        fmt = lambda s: f"{rate(round(s['success_rate'] * n), n)}, {s['max_contact_force']:.1f}"  # noqa: E731
        grid = (f"{'/'.join(f'{k:g}' for k in sweep['grid']['k_scales'])}; "
                f"{'/'.join(f'{d:g}' for d in sweep['grid']['d_scales'])}")
        decision = sweep.get("decision", "")
        print(f"| {e['id']} | {gains_text(e['arms'])} | {prov['source']} | {n} | {grid} | "
              f"{fmt(own) if own else '-'} | {fmt(best)} (K x{best['k_scale']:g}, D x{best['d_scale']:g}) "
              f"| {decision} |")
    return 0


if __name__ == "__main__":
    from common.paths import check_checkout

    check_checkout(__file__)
    sys.exit(main())
