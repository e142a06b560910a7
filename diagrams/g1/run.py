"""Runs one G1 scenario instance and writes what a user reads afterwards.

With a record directory: `recording.html` (Meshcat StaticHtml, offline), `head_camera.png`
(the egocentric view at t = 0), `timeseries.csv` (Telemetry columns), `summary.json`.
Everything recorded so far is written even when the simulation fails part-way (the
summary then says `"status": "failed"` and the error) or is interrupted (Ctrl-C or SIGTERM,
also during the build: `"status": "interrupted"`, the real sim and wall times). JSON goes
through common/jsonio.py (non-finite numbers become null, listed under `non_finite`).
"""
from __future__ import annotations

import contextlib
import csv
import ctypes
import dataclasses
import logging
import os
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator

from common.jsonio import write_json
from common.types import ARMS
from diagrams.g1.pipeline import (
    G1Pipeline,
    ParameterSource,
    build_g1_pipeline,
    initialize_context,
)
from diagrams.g1.spec import G1RunSpec
from diagrams.g1.station import MESHCAT_PUBLISH_PERIOD
from models.g1.config import G1StationConfig
from scenarios.g1.outcomes import active_arms, all_arm_metrics, evaluate_outcomes
from scenarios.g1.schema import Instance, load_scenario, sample_instance

log = logging.getLogger(__name__)


@contextlib.contextmanager
def quiet_native_stdout():
    """Silences C-level stdout for the duration (OSQP, used by differential IK, prints
    "Polishing not needed" on every solve and has no option that Drake's
    DifferentialInverseKinematicsSystem exposes to turn it off). Python's logging goes
    to stderr and is not affected."""
    libc = ctypes.CDLL(None)
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        libc.fflush(None)
        os.dup2(devnull, 1)
        yield
    finally:
        libc.fflush(None)
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def head_camera_image(pipeline: G1Pipeline, root_context) -> np.ndarray:
    """RGB image (H x W x 3, uint8) of the head camera in `root_context`'s state (the
    diagram's `perception_image` port, rendered when evaluated)."""
    image = pipeline.diagram.GetOutputPort("perception_image").Eval(root_context)
    return np.array(image.data[:, :, :3], copy=True)


def label_image(pipeline: G1Pipeline, root_context) -> np.ndarray:
    """Render labels (H x W) of the same view (`perception_label_image`)."""
    image = pipeline.diagram.GetOutputPort("perception_label_image").Eval(root_context)
    return np.array(image.data[:, :, 0], copy=True)


def timeseries(pipeline: G1Pipeline, root_context) -> tuple[list[str], np.ndarray]:
    """(columns, rows) with time first, from the telemetry logger."""
    log_ = pipeline.logger.FindLog(root_context)
    cols = ["time"] + list(pipeline.telemetry_columns)
    if log_.num_samples() == 0:
        return cols, np.zeros((0, len(cols)))
    return cols, np.column_stack([log_.sample_times(), log_.data().T])


def tracking_summary(cols: list[str], rows: np.ndarray) -> dict:
    """Per arm: mean and max distance between desired and measured hand point, and the
    same for z alone [m]."""
    out = {}
    if len(rows) == 0:
        return out
    c = {name: rows[:, i] for i, name in enumerate(cols)}
    for side in ARMS:
        d = np.stack([c[f"{side}_des_{a}"] - c[f"{side}_act_{a}"] for a in "xyz"], axis=1)
        e = np.linalg.norm(d, axis=1)
        out[side] = {
            "mean_error": float(e.mean()), "max_error": float(e.max()),
            "mean_abs_z_error": float(np.abs(d[:, 2]).mean()), "max_abs_z_error": float(np.abs(d[:, 2]).max()),
        }
    return out


def outcome_summary(scenario, cols, rows, *, ok: bool) -> dict:
    """success (all outcome checks pass, and the run completed), the per-check results,
    and the paper's control metrics: top level for the first active arm (right before
    left), all active arms under `arms`."""
    if len(rows) == 0:
        return {"success": False, "outcomes": []}
    result = evaluate_outcomes(scenario.outcomes, cols, rows)
    arms = all_arm_metrics(scenario, cols, rows)
    out = {"success": bool(ok and result["success"]), "outcomes": result["checks"], "arms": arms}
    primary = active_arms(scenario)
    if primary:
        out.update(arms[primary[0]])
        out["primary_arm"] = primary[0]
    return out


def write_plots(record_dir: Path, scenario, cols, rows) -> None:
    """z_tracking.png (desired, compliant, measured hand z) and forces.png (virtual,
    estimated, true contact normal force) for every active arm."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    if len(rows) == 0:
        return
    c = {name: rows[:, i] for i, name in enumerate(cols)}
    arms = active_arms(scenario) or ["right"]
    for fname, series, ylabel in (
        ("z_tracking.png", (("des_z", "desired"), ("cmd_z", "compliant (impedance)"), ("act_z", "measured")),
         "hand z [m]"),
        ("forces.png", (("f_virtual_z", "virtual K e + D ė"), ("f_est_z", "estimated (momentum observer)"),
                        ("f_hand_z", "true contact (plant)"),
                        ("f_hand_peak", "true contact |z|, peak at the plant step since the last sample")),
         "normal force on the hand [N]"),
    ):
        fig, axes = plt.subplots(len(arms), 1, figsize=(9, 3.2 * len(arms)), squeeze=False, sharex=True)
        for ax, side in zip(axes[:, 0], arms):
            for key, label in series:
                if f"{side}_{key}" not in c:
                    continue
                ax.plot(c["time"], c[f"{side}_{key}"], label=label, lw=1.3)
            ax.set_ylabel(ylabel)
            ax.set_title(f"{side} arm")
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=8)
        axes[-1, 0].set_xlabel("time [s]")
        fig.tight_layout()
        fig.savefig(record_dir / fname, dpi=110)
        plt.close(fig)


def write_csv(path: Path, cols: list[str], rows: np.ndarray) -> None:
    """The telemetry as CSV: a header row, then one row per sample (6 significant digits)."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(cols)
        writer.writerows([f"{x:.6g}" for x in r] for r in rows)


@dataclass
class RunResult:
    summary: dict         # what summary.json holds
    pipeline: G1Pipeline  # the built diagram
    context: object       # the simulator's root context at the end
    columns: list         # timeseries columns (time first)
    rows: np.ndarray      # timeseries samples


def selection_summary(pipeline: G1Pipeline, context) -> dict:
    """What perception and retrieval chose (the values the controller ran with), from the
    diagram's `control_parameters` and `task_inference` ports."""
    diagram = pipeline.diagram
    out = {"control_parameters": dataclasses.asdict(diagram.GetOutputPort("control_parameters").Eval(context))}
    if diagram.HasOutputPort("task_inference"):
        out["task_inference"] = dataclasses.asdict(diagram.GetOutputPort("task_inference").Eval(context))
    # The contact reflex's first latch ({arm, time, force, F, phase, limit}), or None.
    if diagram.HasSubsystemNamed("contact_reflex"):
        reflex = diagram.GetSubsystemByName("contact_reflex")
        out["reflex"] = reflex.event(reflex.GetMyContextFromRoot(context))
    return out


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def _attempt(what: str, fn, *args) -> None:
    """Runs one writer of the record directory; a failure is logged, not raised, so the
    writers after it (summary.json last) still run."""
    try:
        fn(*args)
    except Exception as e:  # noqa: BLE001 - write whatever can be written
        log.warning("could not write %s: %s", what, _first_line(e))


def run_instance(instance: Instance, *, record_dir: Path | None = None, duration: float | None = None,
                 control_parameters=None, source=None, name: str = "",
                 cfg: G1StationConfig | None = None, control: str = "position") -> RunResult:
    """Simulates `instance`; the summary is also written to record_dir. `cfg` replaces the
    station configuration (models/g1/g1_station.yaml), e.g. for benchmark variants;
    `control` is the arm control mode (build_g1_pipeline).

    A failure during the simulation ends the run with `"status": "failed"` (returned). An
    interrupt (KeyboardInterrupt: Ctrl-C, or SIGTERM through app.py) during the build or the
    simulation, or a failure during the build, first writes everything recorded so far
    (summary `"status": "interrupted"` or `"failed"`) and is then re-raised, with the
    exception's `partial_results` attribute naming record_dir."""
    duration = float(duration if duration is not None else instance.scenario.duration)
    summary = {"scenario": name, "seed": instance.seed, "duration": duration, "control": control,
               "status": "building",
               # The model error applied to the world (None: the world is the plan's).
               "perturbation": instance.perturbation.summary() if instance.perturbation is not None else None}
    if record_dir is not None:
        record_dir.mkdir(parents=True, exist_ok=True)
    meshcat = pipeline = context = None
    recording = False
    stage = "build"
    pending: BaseException | None = None  # re-raised after writing
    t_build = time.perf_counter()
    t0 = None
    try:
        meshcat = Meshcat() if record_dir is not None else None
        pipeline = build_g1_pipeline(instance, meshcat=meshcat, control_parameters=control_parameters,
                                     source=source, cfg=cfg, control=control)
        simulator = Simulator(pipeline.diagram)
        context = simulator.get_mutable_context()
        initialize_context(pipeline, context)
        if record_dir is not None:
            Image.fromarray(head_camera_image(pipeline, context)).save(record_dir / "head_camera.png")
            meshcat.StartRecording(frames_per_second=1.0 / MESHCAT_PUBLISH_PERIOD,
                                   set_visualizations_while_recording=False)
            recording = True
        summary["build_time"] = time.perf_counter() - t_build
        stage = "simulation"
        summary["status"] = "running"
        t0 = time.perf_counter()
        with quiet_native_stdout():
            simulator.Initialize()
            t0 = time.perf_counter()
            simulator.AdvanceTo(duration)
        summary["status"] = "ok"
    except KeyboardInterrupt as e:  # Ctrl-C, or SIGTERM (app.py raises a subclass)
        summary["status"] = "interrupted"
        at = f" at t={context.get_time():.3f} s" if context is not None and stage == "simulation" else ""
        summary["error"] = f"{type(e).__name__} during the {stage}{at}"
        pending = e
    except Exception as e:  # noqa: BLE001 - keep what was recorded, report the failure
        summary["status"] = "failed"
        summary["error"] = _first_line(e)
        if stage == "build":
            pending = e
        else:
            log.error("simulation failed at t=%.3f s: %s", context.get_time(), summary["error"])
            log.debug("%s", traceback.format_exc())
    except BaseException as e:  # noqa: BLE001 - SystemExit and the like: write, then re-raise
        summary["status"] = "failed"
        summary["error"] = f"{type(e).__name__} during the {stage}"
        pending = e
    wall = time.perf_counter() - t0 if t0 is not None else 0.0
    summary.setdefault("build_time", time.perf_counter() - t_build)
    sim_time = context.get_time() if context is not None else 0.0
    summary.update({
        "sim_time": sim_time, "wall_time": wall,
        "real_time_factor": sim_time / wall if wall > 0 else None,
    })
    if pipeline is not None and context is not None:
        cols, rows = timeseries(pipeline, context)
    else:
        cols, rows = ["time"], np.zeros((0, 1))
    summary["tracking"] = tracking_summary(cols, rows)
    summary.update(outcome_summary(instance.scenario, cols, rows, ok=summary["status"] == "ok"))
    # Per tracked object (and the perturbation's obstacle): its peak single-contact force [N]
    # at the plant rate over the run.
    summary["object_peak_forces"] = {c.removesuffix("_force_peak"): float(rows[:, i].max()) if len(rows) else 0.0
                                     for i, c in enumerate(cols) if c.endswith("_force_peak")}
    if pipeline is not None and context is not None:
        try:
            summary.update(selection_summary(pipeline, context))
        except Exception as e:  # noqa: BLE001 - a failed run may not get this far
            log.debug("no selection summary: %s", e)
    if record_dir is not None:
        if pipeline is not None:
            _attempt("timeseries.csv", write_csv, record_dir / "timeseries.csv", cols, rows)
            _attempt("plots", write_plots, record_dir, instance.scenario, cols, rows)
        if meshcat is not None and pipeline is not None:
            def write_recording():
                if recording:
                    meshcat.StopRecording()
                    meshcat.PublishRecording()
                (record_dir / "recording.html").write_text(meshcat.StaticHtml())
            _attempt("recording.html", write_recording)
        summary["files"] = sorted({p.name for p in record_dir.iterdir()} | {"summary.json"})
        write_json(record_dir / "summary.json", summary, default=str)
    if pending is not None:
        if record_dir is not None:
            with contextlib.suppress(AttributeError, TypeError):
                pending.partial_results = record_dir
        raise pending
    return RunResult(summary=summary, pipeline=pipeline, context=context, columns=cols, rows=rows)


def run(spec: G1RunSpec, *, record_dir: Path | None = None, cfg: G1StationConfig | None = None) -> RunResult:
    """The one G1 run path: `app.py run`, `app.py eval`, `calibrate` and the benchmarks all
    come here. Checks the spec, samples its instance and simulates it (`run_instance`)."""
    from scenarios.catalog import resolve

    scenario = spec.check()
    return run_instance(sample_instance(scenario, spec.seed), record_dir=record_dir,
                        source=spec.parameter_source(scenario), name=resolve(spec.scenario).name, cfg=cfg,
                        control=spec.control)


def ground_truth(instance, station) -> dict:
    """The instance's task and object poses (`station`: the G1Station it was built into)."""
    gt = instance.scenario.ground_truth
    fixed = {o.name for o in instance.scenario.objects if o.fixed}
    objects = []
    for name, X in station.X_WO.items():
        objects.append({"name": name, "xyz": [round(float(v), 5) for v in X.translation()],
                        "quaternion_wxyz": [round(float(v), 6) for v in X.rotation().ToQuaternion().wxyz()],
                        "fixed": name in fixed})
    return {"task_label": gt.task_label, "impedance_id": gt.impedance_id, "gripper_id": gt.gripper_id,
            "seed": instance.seed, "objects": objects}


def render_instance(name: str, seed: int | None, out: Path) -> dict:
    """Renders the head camera for the randomized instance of scenario `name` (g1/NAME or a
    YAML file's path); writes out (PNG) and its ground truth beside it (same name, .json).
    Returns the ground truth."""
    from scenarios.catalog import resolve
    from scenarios.g1.schema import load_scenario_file

    instance = sample_instance(load_scenario_file(resolve(name).path), seed)
    pipeline = build_g1_pipeline(instance)
    context = pipeline.diagram.CreateDefaultContext()  # the plant's defaults: the instance's state
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(head_camera_image(pipeline, context)).save(out)
    truth = {"scenario": name, **ground_truth(instance, pipeline.station)}
    write_json(out.with_suffix(".json"), truth)
    return truth


def example_diagram():
    """The top-level Diagram of g1/apply_pressure (the scenario's seed, the default
    perception path: embedded VLM -> retrieval), built but not simulated; `app.py diagram
    g1` draws it (GetGraphvizString)."""
    instance = sample_instance(load_scenario("g1/apply_pressure"))
    return build_g1_pipeline(instance, source=ParameterSource(vlm="embedded")).diagram
