"""Training data for the Fetch agent from the kinematic expert (diagrams/fetch/kinematic_episode.py):
`app.py dataset fetch` (vlm/fetch/dataset.py shards) and `app.py export-owmm`
(OWMM-Agent's InternVL jsonl, cli/fetch.py).

One sample per decision of an episode the kinematic expert completes (the object placed
on the goal receptacle's surface; the others are counted, listed in the manifest and
skipped): the eight scene frames and the head view, the instruction, the history, the
expert's gold reply and its action / frame / box / box_image fields, in the sample's own
frame order (vlm/fetch/frame_order.py: a seeded permutation per sample, every frame id
renamed consistently).

Episodes run in `workers` spawned processes (common/pool.py, the runner of `app.py eval`
too; each with one thread for BLAS / llvmpipe) and are written in seed order, so the same
seeds give the same samples (the shards' zip members carry write timestamps; their arrays
and meta are identical). An episode whose worker process died twice (killed for memory, a
crash in native code) is listed as not completed, with the death as its reason.
"""
from __future__ import annotations

import logging
import os
import time
from functools import partial
from pathlib import Path

from common.errors import UserError
from common.evaluation import thread_env
from common.pool import Lost, in_order, run_pool
from scenarios.fetch.homes import scenario_episode

log = logging.getLogger("fetch.dataset")
SCENARIO = "pick_place"


def _scenario(name: str):
    from scenarios.fetch.schema import load_scenario, scenario_path

    return load_scenario(scenario_path(name), overrides={"agent": "expert"})


def sample_meta(result, d) -> dict:
    """A decision's sample fields in the episode's own frame order (vlm/fetch/dataset.py)."""
    p = d.parsed
    ok = p is not None and p.ok
    return {"step": d.step, "instruction": result.episode.instruction, "outcomes": list(d.outcomes),
            "summaries": list(d.summaries), "history": d.history, "reply": d.reply,
            "action": p.action if ok else "", "frame": int(p.frame) if ok and p.frame is not None else 0,
            "box": [float(v) for v in p.box] if ok and p.box is not None else None, "box_image": d.box_image}


def episode_samples(seed: int, scenario_name: str = SCENARIO, *, image_size=None, png_dir: str | None = None,
                    split: str = "train") -> dict:
    """Runs the kinematic expert on `seed` and returns its samples, shuffled: with
    `image_size` (W, H) the arrays at that size (agent_image / agent_depth) for
    DatasetWriter; with `png_dir` the full-size images written there as PNG
    (<png_dir>/<seed>/frame_k.png in pose-graph order, ego_NN.png) and OWMM-Agent jsonl
    records (paths relative to png_dir's parent)."""
    from diagrams.fetch.kinematic_episode import run_kinematic_episode
    from vlm.fetch.dataset import agent_depth, agent_image
    from vlm.fetch.frame_order import sample_permutation, shuffle_sample

    t0, c0 = time.perf_counter(), time.process_time()
    scenario = _scenario(scenario_name)
    try:
        result = run_kinematic_episode(episode=scenario_episode(scenario, seed), scenario=scenario)
    except Exception as e:  # noqa: BLE001 - one broken episode is skipped (and listed), not the batch
        first = (str(e).strip().splitlines() or [""])[0]
        log.warning("seed %d: %s: %s", seed, type(e).__name__, first)
        return {"seed": seed, "completed": False, "reason": f"error: {type(e).__name__}: {first}", "decisions": 0,
                "cpu_seconds": time.process_time() - c0, "wall_seconds": time.perf_counter() - t0}
    out = {"seed": seed, "instruction": result.episode.instruction, "completed": result.completed,
           "reason": result.reason, "decisions": len(result.decisions), "renders": result.renders}
    frames = result.pose_graph.frames
    out["kinds"] = [f.spec.kind for f in frames]
    samples = []
    if result.completed:
        for d in result.decisions:
            perm = sample_permutation(seed, d.step)
            samples.append((d, perm, shuffle_sample(sample_meta(result, d), perm)))
    if png_dir is None:
        size = tuple(image_size)
        out["frames"] = [agent_image(f.rgb, size) for f in frames] if result.completed else []
        out["samples"] = [(agent_image(d.rgb, size), agent_depth(d.depth, size), perm, meta)
                          for d, perm, meta in samples]
    else:
        out["records"] = _write_owmm(Path(png_dir), seed, split, frames, samples) if result.completed else []
    out["cpu_seconds"] = time.process_time() - c0
    out["wall_seconds"] = time.perf_counter() - t0
    return out


def _write_owmm(png_dir: Path, seed: int, split: str, frames, samples) -> list[dict]:
    from PIL import Image

    from vlm.fetch.owmm_schema import build_prompt

    d_ep = png_dir / str(seed)
    d_ep.mkdir(parents=True, exist_ok=True)
    root = png_dir.parent
    for f in frames:
        Image.fromarray(f.rgb).save(d_ep / f"frame_{f.index}.png")
    frame_paths = [str((d_ep / f"frame_{k}.png").relative_to(root)) for k in range(1, len(frames) + 1)]
    records = []
    for d, perm, meta in samples:
        ego = d_ep / f"ego_{d.step:02d}.png"
        Image.fromarray(d.rgb).save(ego)
        records.append({
            "id": f"{split}_{seed}_{d.step:02d}",
            "image": [frame_paths[j] for j in perm] + [str(ego.relative_to(root))],
            "conversations": [{"from": "human", "value": build_prompt(meta["instruction"], meta["history"])},
                              {"from": "gpt", "value": meta["reply"]}],
            "action": meta["action"], "frame": meta["frame"], "box": meta["box"], "box_image": meta["box_image"]})
    return records


def _init_worker(env: dict) -> None:
    os.environ.update(env)
    logging.getLogger("drake").setLevel(logging.WARNING)


def lost_episode(seed: int, lost: Lost) -> dict:
    """The result of an episode whose worker died on every attempt (common/pool.py): not
    completed, listed with the death as its reason."""
    return {"seed": seed, "completed": False, "reason": f"error: {lost.error}, {lost.attempts} attempts",
            "decisions": 0, "cpu_seconds": 0.0, "wall_seconds": 0.0}


def run_episodes(seeds, *, workers: int, in_process: bool = False, chunk: int = 200, task=None, **kwargs):
    """Yields `task(seed, **kwargs)` (default episode_samples) in seed order, from `workers`
    spawned processes (common/pool.py: each replaced after `chunk` episodes, so a run's
    leftovers do not pile up; an episode whose worker died is run once more, then yielded
    as `lost_episode`, and no other episode is touched), or here with `in_process`."""
    task = task or episode_samples
    seeds = list(seeds)
    if in_process:
        for s in seeds:
            yield task(s, **kwargs)
        return
    env = thread_env(workers)
    results = run_pool(partial(task, **kwargs), seeds, workers=workers, tasks_per_worker=max(1, chunk),
                       initializer=_init_worker, initargs=(env,), env=env)
    for seed, r in zip(seeds, in_order(results)):
        yield lost_episode(seed, r) if isinstance(r, Lost) else r


def check_seeds(split: str, episodes: int, offset: int) -> list[int]:
    from common.options import check_int
    from scenarios.fetch.splits import SPLIT_BASE, split_seeds, split_size

    if split not in SPLIT_BASE:
        raise UserError(f"--split: {split!r} is not one of {', '.join(sorted(SPLIT_BASE))}")
    size = split_size(split)
    check_int(episodes, "--episodes", lo=1, hi=size)
    # A negative offset, or one past the split's end, would take seeds of another split.
    check_int(offset, "--offset", lo=0, hi=size - episodes)
    return split_seeds(split, episodes, offset=offset)


def generate(*, split: str, episodes: int, out: Path, offset: int = 0, workers: int = 2,
             scenario_name: str = SCENARIO, in_process: bool = False, progress: bool = False) -> dict:
    """Writes `episodes` seeds of `split` as a vlm/fetch/dataset.py dataset in `out`;
    returns the manifest."""
    from vlm.fetch.dataset import IMAGE_SIZE, DatasetWriter
    from vlm.fetch.frame_order import PERMUTATION_STREAM

    seeds = check_seeds(split, episodes, offset)
    _scenario(scenario_name)  # a bad scenario fails here, not in a worker
    writer = DatasetWriter(out, split=split, image_size=IMAGE_SIZE)
    failed, cpu, t0 = [], 0.0, time.perf_counter()
    for i, r in enumerate(run_episodes(seeds, workers=workers, in_process=in_process, scenario_name=scenario_name,
                                       image_size=IMAGE_SIZE)):
        cpu += r["cpu_seconds"]
        if r["completed"]:
            writer.add_episode(seed=r["seed"], instruction=r["instruction"], frames=r["frames"], kinds=r["kinds"],
                               decisions=r["samples"])
        else:
            failed.append({"seed": r["seed"], "reason": r["reason"], "decisions": r["decisions"]})
            log.info("seed %d: not completed (%s); no samples", r["seed"], r["reason"])
        if progress and ((i + 1) % max(10, len(seeds) // 50) == 0 or i + 1 == len(seeds)):
            log.info("%d / %d episodes, %d decisions, %.1f min", i + 1, len(seeds), writer.n_decisions,
                     (time.perf_counter() - t0) / 60)
    wall = time.perf_counter() - t0
    generator = {
        "name": "kinematic expert (diagrams/fetch/kinematic_episode.py)", "scenario": scenario_name,
        "seeds": [seeds[0], seeds[-1]], "episodes_run": len(seeds), "not_completed": failed,
        "frame_order": f"per sample: numpy default_rng([seed, {PERMUTATION_STREAM}, step]).permutation(8); "
                       "frame ids renamed in every field (vlm/fetch/frame_order.py)",
        "workers": workers, "wall_seconds": round(wall, 2), "worker_cpu_seconds": round(cpu, 2)}
    return writer.close(generator=generator)


def export_owmm(*, episodes: int, split: str, out: Path, scenario_name: str = SCENARIO, offset: int = 0,
                workers: int = 1, in_process: bool = False) -> dict:
    """OUT/owmm_<split>.jsonl: one sample per decision of the kinematic expert's completed
    episodes, {"id", "image": [9 paths], "conversations": [human, gpt], "action", "frame",
    "box", "box_image"}; the human turn is vlm/fetch/owmm_schema.build_prompt (Image-1..8
    the scene frames in the sample's order, Image-9 the head view), the gpt turn the gold
    reply; the full-size images are PNGs in OUT/images/<seed>/."""
    from common.jsonio import dumps

    seeds = check_seeds(split, episodes, offset)
    _scenario(scenario_name)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jsonl = out / f"owmm_{split}.jsonl"
    n_samples, n_ok, failed = 0, 0, []
    with open(jsonl, "w") as fh:
        for r in run_episodes(seeds, workers=workers, in_process=in_process, scenario_name=scenario_name,
                              png_dir=str(out / "images"), split=split):
            if r["completed"]:
                n_ok += 1
                for rec in r["records"]:
                    fh.write(dumps(rec) + "\n")
                    n_samples += 1
            else:
                failed.append(r["seed"])
            print(f"seed {r['seed']}: completed={r['completed']} decisions={r['decisions']}"
                  + ("" if r["completed"] else f" ({r['reason']})"), flush=True)
    result = {"episodes": episodes, "successful": n_ok, "not_completed": failed, "samples": n_samples,
              "file": str(jsonl)}
    print(dumps(result))
    return result


def cmd_dataset_fetch(args) -> int:
    from common.options import check_int

    check_int(args.workers, "--workers", lo=1, hi=64)
    if not args.episodes:
        raise UserError("dataset fetch: --episodes is required")
    m = generate(split=args.split, episodes=args.episodes, out=Path(args.out), offset=args.offset,
                 workers=args.workers, scenario_name=args.scenario, progress=True)
    g = m["generator"]
    skipped = len(g["not_completed"])
    per = g["wall_seconds"] / max(1, g["episodes_run"])
    print(f"wrote {m['episodes']} episodes ({m['decisions']} decisions) of {args.split} seeds "
          f"{g['seeds'][0]}..{g['seeds'][1]} to {args.out}; {skipped} not completed by the expert; "
          f"{per:.2f} s per episode with {args.workers} worker(s)")
    return 0

