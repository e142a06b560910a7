"""Task outcomes of a G1 run, measured from the plant (contact results and poses recorded
by Telemetry), and the control metrics of the paper's table.

A scenario lists its checks in `outcomes:` (see `OutcomeCheck`); a run succeeds when all
pass. Forces are the plant's true contact forces, never the controller's estimate.

Checks of a maximum (contact_kept's `max`, max_force, peak_force_band) and the metrics'
`max_contact_force` read the peak columns (``{side}_f_hand_peak``, ``{object}_force_peak``:
the maxima at the plant's step since the previous sample, systems/g1/contact_peaks.py),
so a contact peak between two 25 Hz samples counts; fractions of a window (in contact,
inside a band) count the samples themselves. A time series without peak columns (older
recordings, synthetic tests) falls back to the sampled values.
"""
from __future__ import annotations

import math

import numpy as np

from common.types import ARMS

# A hand is "in contact" when the true contact force on its gripper exceeds this [N].
CONTACT_THRESHOLD_N = 0.2


def _col(columns, rows, name):
    return rows[:, columns.index(name)]


def _hand_peak(columns, rows, side):
    """Per sample, the largest |f_z| on the arm's gripper since the previous sample."""
    name = f"{side}_f_hand_peak"
    if name in columns:
        return _col(columns, rows, name)
    return np.abs(_col(columns, rows, f"{side}_f_hand_z"))


def _object_peak(columns, rows, obj):
    """Per sample, the largest single-contact force on the object since the previous sample."""
    name = f"{obj}_force_peak"
    return _col(columns, rows, name if name in columns else f"{obj}_force")


def _window(t, window):
    if not window:
        return np.ones_like(t, dtype=bool)
    return (t >= window[0]) & (t <= window[1])


def check_outcome(check, columns, rows) -> dict:
    """Evaluates one OutcomeCheck; returns {kind, object/arm, passed, value, reason}."""
    t = _col(columns, rows, "time")
    w = _window(t, check.window)
    result = {"kind": check.kind, "object": check.object, "arm": check.arm}
    if check.kind in ("contact_kept", "force_band"):
        f = np.stack([_col(columns, rows, f"{check.arm}_f_hand_{a}") for a in "xyz"], axis=1)[w]
        if check.kind == "contact_kept":
            in_contact = np.linalg.norm(f, axis=1) > CONTACT_THRESHOLD_N
            frac = float(in_contact.mean()) if len(in_contact) else 0.0
            fz_peak = _hand_peak(columns, rows, check.arm)[w]
            peak = float(fz_peak.max()) if len(fz_peak) else 0.0
            ok_contact = frac >= check.fraction
            ok_force = math.isnan(check.max) or peak <= check.max
            result.update(passed=bool(ok_contact and ok_force), value=frac, peak_normal_force=peak,
                          reason="" if ok_contact and ok_force else (
                              f"lost contact: {frac:.0%} of samples in contact < {check.fraction:.0%}" if not ok_contact
                              else f"pressed too hard: peak normal force {peak:.1f} N > {check.max} N"))
        else:
            fz = f[:, 2]
            inside = (fz >= check.min) & (fz <= check.max)
            frac = float(inside.mean()) if len(inside) else 0.0
            mean = float(fz.mean()) if len(fz) else 0.0
            result.update(passed=bool(frac >= check.fraction), value=frac, mean_normal_force=mean,
                          reason="" if frac >= check.fraction else
                          "the run ended before the press window" if not len(fz) else
                          f"normal force in [{check.min}, {check.max}] N for {frac:.0%} of the press "
                          f"(< {check.fraction:.0%}; mean {mean:.1f} N)")
        return result
    force = _object_peak(columns, rows, check.object)
    z = _col(columns, rows, f"{check.object}_z")
    if check.kind == "max_force":
        peak = float(force[w].max())
        result.update(passed=bool(peak <= check.max), value=peak,
                      reason="" if peak <= check.max else f"crushed: peak contact force {peak:.1f} N > {check.max} N")
    elif check.kind == "peak_force_band":
        peak = float(force[w].max())
        ok = check.min <= peak <= check.max
        result.update(passed=bool(ok), value=peak, reason="" if ok else
                      f"peak force {peak:.1f} N outside [{check.min}, {check.max}] N")
    elif check.kind == "placed":
        xy = np.array([_col(columns, rows, f"{check.object}_{a}")[-1] for a in "xy"])
        zone = np.array([_col(columns, rows, f"{check.zone}_{a}")[-1] for a in "xy"])
        dist = float(np.linalg.norm(xy - zone))
        tilt = float(_col(columns, rows, f"{check.object}_tilt")[-1] - _col(columns, rows, f"{check.object}_tilt")[0])
        reasons = []
        if dist > check.radius:
            reasons.append(f"set down {dist * 100:.1f} cm from its zone (> {check.radius * 100:.0f} cm)")
        if abs(tilt) > check.max_tilt_deg:
            reasons.append(f"not upright: tilted {tilt:.0f} deg")
        result.update(passed=not reasons, value=dist, tilt_deg=tilt, reason="; ".join(reasons))
    elif check.kind == "lifted":
        rise = z - z[0]
        lifted = rise >= check.height
        held, best = False, 0.0
        dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
        n_hold = max(1, int(round(check.hold / dt)))
        for k in range(0, len(z) - n_hold + 1):
            seg = slice(k, k + n_hold)
            if lifted[seg].all() and (z[seg].max() - z[seg].min()) <= check.max_slip:
                held = True
                break
        best = float(rise.max())
        reason = "" if held else (
            f"dropped or never lifted: best rise {best * 100:.1f} cm < {check.height * 100:.0f} cm"
            if best < check.height else f"slipped: not held {check.hold} s within {check.max_slip * 100:.0f} cm")
        result.update(passed=held, value=best, reason=reason)
    else:
        raise ValueError(f"unknown outcome kind {check.kind!r}")
    return result


def evaluate_outcomes(checks, columns, rows) -> dict:
    results = [check_outcome(c, columns, rows) for c in checks]
    return {"success": bool(results) and all(r["passed"] for r in results), "checks": results}


def active_arms(scenario) -> list[str]:
    """Arms with a motion, right first (the paper's rows list R before L)."""
    return [side for side in ("right", "left") if scenario.arm(side).waypoints]


def control_metrics(columns, rows, side: str) -> dict:
    """The paper's table for one arm: z tracking error, peak virtual normal force, and what
    the paper could not measure: the true peak contact normal force at the hand (at the
    plant's step: the peak column) and the correlation of the two forces over the run
    (sampled)."""
    z_des = _col(columns, rows, f"{side}_des_z")
    z_act = _col(columns, rows, f"{side}_act_z")
    fv = _col(columns, rows, f"{side}_f_virtual_z")
    ft = _col(columns, rows, f"{side}_f_hand_z")
    ft_peak = _hand_peak(columns, rows, side)
    err = np.abs(z_des - z_act)
    corr = float("nan")
    if np.std(fv) > 1e-9 and np.std(ft) > 1e-9:
        corr = float(np.corrcoef(fv, ft)[0, 1])
    return {"mean_abs_z_err": float(err.mean()), "max_abs_z_err": float(err.max()),
            "max_virtual_force": float(np.abs(fv).max()), "max_contact_force": float(ft_peak.max()),
            "force_correlation": corr}


def all_arm_metrics(scenario, columns, rows) -> dict:
    return {side: control_metrics(columns, rows, side) for side in ARMS if scenario.arm(side).waypoints}
