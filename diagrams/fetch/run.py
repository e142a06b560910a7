"""Runs one Fetch episode: builds the top-level diagram (diagrams/fetch/pipeline.py, which
renders the pose graph with the station), simulates until the episode monitor ends it, and
writes summary.json, steps.jsonl, frames/, ego/ and (when recording) recording.html, also
when the run fails part-way. Results are read from the diagram's exported output ports
(`flags`, `status`, `action`).

`example_diagram()` is the built diagram of fetch/quick with the expert (for drawing it).
"""

from pathlib import Path

import numpy as np

from diagrams.fetch.pipeline import build_fetch_pipeline
from scenarios.fetch.homes import Episode
from scenarios.fetch.schema import FetchScenario


def make_policy(scenario: FetchScenario):
    if scenario.agent == "expert":
        return "expert"
    from skills.fetch.policies import ReplayPolicy

    return ReplayPolicy(scenario.replies)



def run_episode(*, episode: Episode, scenario: FetchScenario, policy=None, out_dir: Path | None = None,
                record: bool = False, log=None, on_decision=None) -> dict:
    """Builds the top-level diagram (which renders the pose graph), simulates until the
    monitor ends the episode, and returns the summary. With `out_dir`: writes summary.json, steps.jsonl,
    frames/, ego/ and (with `record`) recording.html, also when the run fails part-way."""
    import json
    import time as _time

    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import EventStatus

    out_dir = Path(out_dir) if out_dir is not None else None
    steps_log: list[dict] = []
    if out_dir is not None:
        (out_dir / "ego").mkdir(parents=True, exist_ok=True)
        (out_dir / "frames").mkdir(parents=True, exist_ok=True)
        (out_dir / "steps.jsonl").write_text("")

    extra_hook = on_decision

    def on_decision(obs, action):
        if extra_hook is not None:
            extra_hook(obs, action)
        p = action.parsed
        entry = {"step": action.seq, "time": round(action.time, 3), "reply": action.reply,
                 "valid": bool(p is not None and p.ok),
                 "history_before": list(obs.status.history[-3:]),
                 "base": [round(float(v), 3) for v in obs.robot_q[:3]]}
        if p is not None and not p.ok:
            entry["error"] = p.message
        steps_log.append(entry)
        if out_dir is not None:
            from PIL import Image

            Image.fromarray(obs.rgb).save(out_dir / "ego" / f"step_{action.seq:02d}.png")
            with open(out_dir / "steps.jsonl", "a") as fh:
                fh.write(json.dumps(entry) + "\n")

    meshcat = None
    if record and out_dir is not None:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
    policy = policy if policy is not None else make_policy(scenario)
    t_build = _time.time()
    pipeline = build_fetch_pipeline(episode=episode, scenario=scenario, policy=policy, meshcat=meshcat,
                                    on_decision=on_decision)
    diagram, visualizer = pipeline.diagram, pipeline.visualizer
    if out_dir is not None:
        from PIL import Image

        for f in pipeline.scene_frames.frames:
            Image.fromarray(f.rgb).save(out_dir / "frames" / f"frame_{f.index}.png")
        (out_dir / "frames" / "frames.json").write_text(json.dumps(
            [{"index": f.index, "kind": f.spec.kind, "base": f.spec.base, "head": f.spec.head,
              "X_WC": np.round(f.X_WC, 6).tolist()} for f in pipeline.scene_frames.frames], indent=1))
    build_time = _time.time() - t_build
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    flags_port, status_port, action_port = (diagram.GetOutputPort(n) for n in ("flags", "status", "action"))

    def monitor(root_context):
        flags = flags_port.Eval(root_context)
        return EventStatus.ReachedTermination(diagram, flags.done_reason) if flags.done \
            else EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    if visualizer is not None:
        visualizer.StartRecording(False)
    error = ""
    t0 = _time.time()
    c0 = _time.process_time()
    try:
        simulator.Initialize()
        simulator.AdvanceTo(scenario.max_sim_time + 1.0)
    except BaseException as e:  # write what we have (also on Ctrl-C), then re-raise
        error = f"{type(e).__name__}: {e}"
        raise
    finally:
        wall = _time.time() - t0
        cpu = _time.process_time() - c0
        sim_time = context.get_time()
        flags = flags_port.Eval(context)
        status = status_port.Eval(context)
        last_action = action_port.Eval(context)
        summary = {
            "seed": episode.seed, "instruction": episode.instruction,
            "target": episode.target_object.name, "start_receptacle": episode.start_receptacle,
            "goal_receptacle": episode.goal_receptacle,
            "success_strict": flags.success_strict, "success_lenient": flags.success_lenient,
            "stages": {"at_object": flags.at_object, "holding": flags.holding, "at_goal": flags.at_goal,
                       "placed": flags.placed},
            "dead_loop": flags.dead_loop, "dead_loop_reason": flags.dead_loop_reason,
            # Decisions whose outcome is in the history (a reply made in the very tick the
            # episode ended is not counted; `decisions` counts every reply).
            "steps": status.seq, "decisions": last_action.seq, "done_reason": flags.done_reason or ("error" if error else "time limit"),
            "sim_time": round(sim_time, 3), "wall_time": round(wall, 3), "build_time": round(build_time, 3),
            "real_time_factor": round(sim_time / wall, 3) if wall > 0 else None,
            # CPU time of this process during the simulation (all threads): the machine-load
            # independent speed; real_time_factor_cpu = sim_time / cpu_time.
            "cpu_time": round(cpu, 3),
            "real_time_factor_cpu": round(sim_time / cpu, 3) if cpu > 0 else None,
            "object_final": [round(v, 4) for _, v in flags.extra],
            "history": list(status.history), "error": error,
        }
        if out_dir is not None:
            (out_dir / "summary.json").write_text(json.dumps(summary, indent=1))
            if visualizer is not None:
                visualizer.StopRecording()
                visualizer.PublishRecording()
                (out_dir / "recording.html").write_text(meshcat.StaticHtml())
        if log is not None:
            log(summary)
    return summary


def example_diagram():
    """The built top-level Diagram of fetch/quick with the expert agent (not simulated), for
    `app.py diagram fetch` (GetGraphvizString)."""
    from scenarios.fetch.homes import make_episode, single_table_episode
    from scenarios.fetch.schema import load_scenario, scenario_path

    scenario = load_scenario(scenario_path("fetch/quick"), overrides={"agent": "expert"})
    episode = single_table_episode() if scenario.layout == "single_table" else make_episode(scenario.seed)
    return build_fetch_pipeline(episode=episode, scenario=scenario, policy=make_policy(scenario)).diagram
