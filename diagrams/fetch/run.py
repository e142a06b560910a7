"""Runs one Fetch episode: builds the top-level diagram (diagrams/fetch/pipeline.py, which
renders the pose graph with the station), simulates until the episode monitor ends it, and
writes summary.json, steps.jsonl, frames/, ego/ and (when recording) recording.html, also
when the run fails part-way or is interrupted (Ctrl-C, SIGTERM; summary `status`). JSON goes
through common/jsonio.py (valid JSON: non-finite numbers become null). Results are read from
the diagram's exported output ports (`flags`, `status`, `action`).

`example_diagram()` is the built diagram of fetch/quick with the expert (for drawing it).
"""

from pathlib import Path

import numpy as np

from common.jsonio import append_jsonl, write_json
from diagrams.fetch.pipeline import build_fetch_pipeline
from diagrams.fetch.spec import FetchRunSpec
from scenarios.fetch.homes import Episode, scenario_episode
from scenarios.fetch.schema import FetchScenario


def make_policy(scenario: FetchScenario):
    """The scenario's agent (vlm/fetch/agents.py): "expert" (built by the pipeline) or a policy."""
    from vlm.fetch.agents import make_policy as make

    return make(scenario.agent, replies=scenario.replies)



def run(spec: FetchRunSpec, *, out_dir: Path | None = None, record: bool = False) -> dict:
    """The one Fetch run path: `app.py run`, `app.py eval` and the benchmarks all come here.
    Checks the spec, generates its episode (home, objects, instruction) and runs it
    (`run_episode`); returns the summary."""
    from scenarios.catalog import resolve

    scenario = spec.check()
    return run_episode(episode=scenario_episode(scenario, scenario.seed), scenario=scenario, out_dir=out_dir,
                       record=record, name=resolve(spec.scenario).name)


def run_episode(*, episode: Episode, scenario: FetchScenario, policy=None, out_dir: Path | None = None,
                record: bool = False, log=None, on_decision=None, name: str = "") -> dict:
    """Builds the top-level diagram (which renders the pose graph), simulates until the
    monitor ends the episode, and returns the summary. With `out_dir`: writes summary.json, steps.jsonl,
    frames/, ego/ and (with `record`) recording.html, also when the run fails part-way or is
    interrupted (KeyboardInterrupt: Ctrl-C, or SIGTERM through app.py; also during the build);
    the summary's `status` is then "failed" or "interrupted" and the exception is re-raised
    with its `partial_results` attribute naming out_dir."""
    import contextlib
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
        if action.unavailable:  # no reply: the agent's server did not answer
            entry["agent_unavailable"] = action.unavailable
        steps_log.append(entry)
        if out_dir is not None:
            from PIL import Image

            Image.fromarray(obs.rgb).save(out_dir / "ego" / f"step_{action.seq:02d}.png")
            with open(out_dir / "steps.jsonl", "a") as fh:
                append_jsonl(fh, entry)

    from vlm.fetch.agents import agent_name

    summary_agent = scenario.agent if policy is None else agent_name(policy)
    meshcat = visualizer = context = None
    ports = None
    stage = "build"
    error = ""
    t_build = _time.time()
    build_time = 0.0
    t0 = c0 = None
    try:
        if record and out_dir is not None:
            from pydrake.geometry import Meshcat

            meshcat = Meshcat()
        policy = policy if policy is not None else make_policy(scenario)
        summary_agent = agent_name(policy)
        pipeline = build_fetch_pipeline(episode=episode, scenario=scenario, policy=policy, meshcat=meshcat,
                                        on_decision=on_decision)
        diagram, visualizer = pipeline.diagram, pipeline.visualizer
        if out_dir is not None:
            from PIL import Image

            for f in pipeline.scene_frames.frames:
                Image.fromarray(f.rgb).save(out_dir / "frames" / f"frame_{f.index}.png")
            write_json(out_dir / "frames" / "frames.json",
                       [{"index": f.index, "kind": f.spec.kind, "base": f.spec.base, "head": f.spec.head,
                         "X_WC": np.round(f.X_WC, 6)} for f in pipeline.scene_frames.frames], indent=1)
        build_time = _time.time() - t_build
        simulator = Simulator(diagram)
        context = simulator.get_mutable_context()
        ports = tuple(diagram.GetOutputPort(n) for n in ("flags", "status", "action"))
        flags_port = ports[0]

        def monitor(root_context):
            flags = flags_port.Eval(root_context)
            return EventStatus.ReachedTermination(diagram, flags.done_reason) if flags.done \
                else EventStatus.Succeeded()

        simulator.set_monitor(monitor)
        if visualizer is not None:
            visualizer.StartRecording(False)
        stage = "simulation"
        t0 = _time.time()
        c0 = _time.process_time()
        simulator.Initialize()
        simulator.AdvanceTo(scenario.max_sim_time + 1.0)
    except BaseException as e:  # write what we have (also on Ctrl-C / SIGTERM), then re-raise
        error = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
        status = "interrupted" if isinstance(e, KeyboardInterrupt) else "failed"
        if out_dir is not None:
            with contextlib.suppress(AttributeError, TypeError):
                e.partial_results = out_dir
        raise
    else:
        status = "ok"
    finally:
        if build_time == 0.0:
            build_time = _time.time() - t_build
        wall = _time.time() - t0 if t0 is not None else 0.0
        cpu = _time.process_time() - c0 if c0 is not None else 0.0
        sim_time = context.get_time() if context is not None else 0.0
        summary = {"scenario": name, "seed": episode.seed, "instruction": episode.instruction,
                   "target": episode.target_object.name, "start_receptacle": episode.start_receptacle,
                   "goal_receptacle": episode.goal_receptacle, "agent": summary_agent, "status": status}
        evaluated = None
        if ports is not None:
            try:
                evaluated = tuple(port.Eval(context) for port in ports)
            except Exception as e:  # noqa: BLE001 - still write the summary
                error = error or f"{type(e).__name__}: {e}"
        if evaluated is not None:
            flags, ep_status, last_action = evaluated
            # An unavailable server's no-reply is the last action, and not a decision.
            no_reply = 1 if last_action.unavailable else 0
            replies = last_action.seq - no_reply
            decide_total = last_action.decide_seconds_total - (last_action.decide_seconds if no_reply else 0.0)
            summary.update({
                "success_strict": flags.success_strict, "success_lenient": flags.success_lenient,
                "stages": {"at_object": flags.at_object, "holding": flags.holding, "at_goal": flags.at_goal,
                           "placed": flags.placed},
                "dead_loop": flags.dead_loop, "dead_loop_reason": flags.dead_loop_reason,
                # The agent's server did not answer within its retries (done_reason "agent
                # unavailable"): the episode is not scored, neither a success nor a failure.
                "agent_unavailable": bool(last_action.unavailable),
                # Decisions whose outcome is in the history (a reply made in the very tick the
                # episode ended is not counted; `decisions` counts every reply).
                "steps": ep_status.seq - (no_reply if ep_status.seq == last_action.seq else 0),
                "decisions": replies,
                # the policy's decide alone (moved under timing by app.py eval)
                "seconds_per_decision": round(decide_total / replies, 4) if replies else None,
                "done_reason": (flags.done_reason
                                or {"ok": "time limit", "interrupted": "interrupted"}.get(status, "error")),
                "object_final": [round(v, 4) for _, v in flags.extra],
                "history": list(ep_status.history),
            })
        else:  # ended during the build (nothing was simulated) or the ports could not be read
            summary.update({
                "success_strict": False, "success_lenient": False,
                "stages": {"at_object": False, "holding": False, "at_goal": False, "placed": False},
                "dead_loop": False, "dead_loop_reason": "", "agent_unavailable": False, "steps": 0, "decisions": 0,
                "done_reason": "interrupted" if status == "interrupted" else "error",
                "object_final": [], "history": [],
            })
        summary["success"] = bool(summary["success_strict"])
        summary.update({
            "stage": stage,
            "sim_time": round(sim_time, 3), "wall_time": round(wall, 3), "build_time": round(build_time, 3),
            "real_time_factor": round(sim_time / wall, 3) if wall > 0 else None,
            # CPU time of this process during the simulation (all threads): the machine-load
            # independent speed; real_time_factor_cpu = sim_time / cpu_time.
            "cpu_time": round(cpu, 3),
            "real_time_factor_cpu": round(sim_time / cpu, 3) if cpu > 0 else None,
            "error": error,
        })
        if out_dir is not None:
            write_json(out_dir / "summary.json", summary, indent=1)
            if visualizer is not None:
                try:
                    visualizer.StopRecording()
                    visualizer.PublishRecording()
                    (out_dir / "recording.html").write_text(meshcat.StaticHtml())
                except Exception as e:  # noqa: BLE001 - the summary is written; report and go on
                    import logging

                    logging.getLogger(__name__).warning("could not write recording.html: %s", e)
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
