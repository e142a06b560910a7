"""Command-line entry points of the Fetch home station.

- `list_scenarios() -> list[str]`: the `fetch/...` scenario names (scenarios/fetch/*.yaml),
  for `app.py list`.
- `run_fetch(name, args) -> int`: runs one episode of scenario `fetch/NAME` (dispatched by
  `app.py run fetch/NAME`). Reads from `args` (all optional): `agent` ("expert" | "replay"),
  `seed` (int), `record` (output directory; default out/fetch/NAME_SEED), `max_steps` (int).
  Writes summary.json, steps.jsonl, frames/, ego/ and recording.html (Meshcat, also when the
  run fails part-way). Returns 0 on strict success, 1 when the task failed.
- `export-owmm` (registered here): the expert's decision points as OWMM-Agent fine-tuning
  data (InternVL conversation jsonl, nine images per sample).
"""
from __future__ import annotations

import logging
from pathlib import Path

from common.errors import UserError
from common.jsonio import dumps
from common.options import check_int
from common.paths import REPO
from scenarios.fetch.schema import scenario_path

ROOT = REPO
log = logging.getLogger("fetch")


def _episode(scenario, seed: int):
    from scenarios.fetch.homes import make_episode, single_table_episode

    if scenario.layout == "single_table":
        return single_table_episode()
    try:
        return make_episode(seed, num_objects=None if scenario.num_objects < 0 else scenario.num_objects)
    except RuntimeError as e:
        raise UserError(f"seed {seed}: {e}") from None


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
    episode = _episode(scenario, scenario.seed)
    out = getattr(args, "record", None)
    out_dir = Path(out) if out else ROOT / "out" / "fetch" / f"{stem}_{episode.seed}"
    log.info("%s seed %d: %s", ref.name, episode.seed, episode.instruction)
    summary = run_episode(episode=episode, scenario=scenario, out_dir=out_dir, record=True)
    print(f"{ref.name} seed {episode.seed}: strict={summary['success_strict']} "
          f"lenient={summary['success_lenient']} steps={summary['steps']} "
          f"sim={summary['sim_time']:.1f}s rtf={summary['real_time_factor']} -> {out_dir}")
    return 0 if summary["success_strict"] else 1


# ----------------------------------------------------------------------------------------------
def export_owmm(*, episodes: int, split: str, out: Path, scenario_name: str = "pick_place", offset: int = 0) -> dict:
    """Runs the expert on `episodes` seeds of `split` and writes OUT/owmm_<split>.jsonl: one
    sample per decision point, {"id", "image": [9 paths], "conversations": [human, gpt]} with
    the prompt of vlm/fetch/owmm_schema.build_prompt (Image-1..8 the scene frames, Image-9 the
    head view) and the expert's JSON reply. Images go to OUT/images/<seed>/."""
    from PIL import Image

    from diagrams.fetch.run import run_episode
    from scenarios.fetch.homes import split_seeds
    from scenarios.fetch.schema import load_scenario
    from vlm.fetch.owmm_schema import build_prompt

    scenario = load_scenario(scenario_path(scenario_name), overrides={"agent": "expert"})
    try:
        seeds = split_seeds(split, episodes, offset=offset)
    except ValueError as e:
        raise UserError(str(e)) from None
    out.mkdir(parents=True, exist_ok=True)
    jsonl = out / f"owmm_{split}.jsonl"
    n_samples, n_ok = 0, 0
    with open(jsonl, "w") as fh:
        for seed in seeds:
            episode = _episode(scenario, seed)
            img_dir = out / "images" / str(seed)
            img_dir.mkdir(parents=True, exist_ok=True)
            samples = []

            def on_decision(obs, action, seed=seed, img_dir=img_dir, samples=samples):
                if not obs.pose_graph.frames:
                    return
                if not (img_dir / "frame_1.png").exists():
                    for f in obs.pose_graph.frames:
                        Image.fromarray(f.rgb).save(img_dir / f"frame_{f.index}.png")
                ego = img_dir / f"ego_{action.seq:02d}.png"
                Image.fromarray(obs.rgb).save(ego)
                images = [str((img_dir / f"frame_{k}.png").relative_to(out)) for k in range(1, 9)]
                images.append(str(ego.relative_to(out)))
                samples.append({
                    "id": f"{split}_{seed}_{action.seq:02d}", "image": images,
                    "conversations": [
                        {"from": "human", "value": build_prompt(episode.instruction, obs.observation.history_text())},
                        {"from": "gpt", "value": action.reply}]})

            s = run_episode(episode=episode, scenario=scenario, on_decision=on_decision)
            if s["success_strict"]:  # only successful expert episodes become training data
                n_ok += 1
                for sample in samples:
                    fh.write(dumps(sample) + "\n")
                    n_samples += 1
            print(f"seed {seed}: strict={s['success_strict']} decisions={len(samples)}", flush=True)
    result = {"episodes": episodes, "successful": n_ok, "samples": n_samples, "file": str(jsonl)}
    print(dumps(result))
    return result


def _export_handler(args) -> int:
    from scenarios.fetch.homes import SPLIT_SIZE

    check_int(args.episodes, "--episodes", lo=1, hi=SPLIT_SIZE)
    # A negative offset, or one past the split's end, would take seeds of another split.
    check_int(args.offset, "--offset", lo=0, hi=SPLIT_SIZE - args.episodes)
    export_owmm(episodes=args.episodes, split=args.split, out=Path(args.out), scenario_name=args.scenario,
                offset=args.offset)
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("export-owmm", help="write the Fetch expert's decisions as OWMM-Agent jsonl")
    p.add_argument("--episodes", type=int, default=10, help="number of episodes (seeds of the split)")
    p.add_argument("--split", default="train", choices=["train", "val", "test"])
    p.add_argument("--offset", type=int, default=0, help="skip this many seeds of the split")
    p.add_argument("--scenario", default="pick_place", help="fetch scenario whose settings to use")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=_export_handler)
