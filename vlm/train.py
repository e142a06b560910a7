"""Training the embedded model (`app.py train`): seeded, deterministic, CPU.

Every image is trained on every question of the tree at once (multi-label binary
cross-entropy over the question table; the ground truth is the dataset's `answers`, from
what is visible). Augmentation (seeded): a shift of up to 4 px (edge padding, one per
batch), brightness x U(0.8, 1.2) and per-channel gain x U(0.93, 1.07) per image. No
flips: left and right mean different hands. Every batch also gets SYNTHETIC negatives
(`synthetic_batch`: uniform colours, gradients, noise, colour patchworks; every answer
"no"), so that images with no scene at all end in `unknown`. Adam, one-cycle learning
rate, the epoch with the best held-out tree accuracy is kept. The confidence below which
a label is not used (`min_confidence`, stored in the weights' metadata) is chosen on the
held-out split: the threshold with the best held-out accuracy when an abstention counts
as `unknown`. Writes the weights (safetensors) and the model card.

Fine-tuning (`init`, `app.py train --init WEIGHTS`): the network starts from an existing
weights file (checked like the loader checks it, vlm/embedded.py: load_weights; its
architecture must be this one), its held-out accuracy before training is logged and kept
in the metadata (`init.val`), and the metadata records what the starting model was trained
on. Use a lower learning rate for it (the CLI's default with --init: FINE_TUNE_LR).
"""
from __future__ import annotations

import json
import logging
import platform
import time
from pathlib import Path

import numpy as np
from PIL import Image

from common.errors import UserError
from common.paths import REPO
from common.weights import TABLE as SHA256_TABLE
from common.weights import record as record_sha256
from vlm.embedded import (
    ARCH,
    WEIGHTS,
    build_net,
    embed_questions,
    load_weights,
    save_weights,
    to_tensor,
)
from vlm.g1.seeds import RANGES, split_of
from vlm.tree import load_tree

log = logging.getLogger(__name__)

CARD = WEIGHTS.parent / "MODEL_CARD.md"
LR = 2e-3             # from scratch
FINE_TUNE_LR = 3e-4   # from --init weights


def load_dataset(dirs: list[Path], tree, *, split: str) -> dict:
    images, answers, records = [], [], []
    nodes = list(tree.nodes)
    for d in dirs:
        d = Path(d)
        labels = d / "labels.jsonl"
        if not labels.is_file():
            raise UserError(f"{d}: no labels.jsonl (make it with `app.py dataset --out {d}`)")
        for line_no, line in enumerate(labels.read_text().splitlines(), 1):
            r = json.loads(line)
            if split_of(int(r["seed"])) != split:
                raise UserError(f"{labels}:{line_no}: seed {r['seed']} is not in the {split} range "
                                f"{RANGES[split][0]}..{RANGES[split][1] - 1} (vlm/g1/seeds.py)")
            if set(r["answers"]) != set(nodes):
                raise UserError(f"{labels}:{line_no}: answers do not match the question tree's nodes")
            images.append(np.asarray(Image.open(d / r["file"]).convert("RGB"), dtype=np.uint8))
            answers.append([bool(r["answers"][k]) for k in nodes])
            records.append(r)
    if not images:
        raise UserError(f"no images in {', '.join(map(str, dirs))}")
    return {"images": np.stack(images), "answers": np.asarray(answers, dtype=np.float32), "records": records,
            "dirs": [str(d) for d in dirs], "recipes": [_recipe_of(Path(d)) for d in dirs],
            "sources": [(str(d), _recipe_of(Path(d)), seed_runs(sorted(int(json.loads(line)["seed"]) for line in
                         (Path(d) / "labels.jsonl").read_text().splitlines()))) for d in dirs]}


def _recipe_of(d: Path) -> str:
    """The recipe a dataset directory was made with (its manifest; in_distribution if none)."""
    try:
        return str(json.loads((d / "manifest.json").read_text()).get("recipe", "in_distribution"))
    except (OSError, ValueError):
        return "in_distribution"


def init_net(path: Path, tree):
    """The network of an existing weights file (validated by vlm.embedded.load_weights) and
    what the file says about its own training, for fine-tuning."""
    net, arch, questions, meta, _ = load_weights(path)
    if arch != ARCH:
        raise UserError(f"{path}: --init weights have architecture {arch}, this trainer builds {ARCH}")
    if list(questions) != list(tree.questions):
        log.warning("%s: its question table differs from vlm/questions/g1.yaml; the network is question-"
                    "conditioned, training continues with the tree's questions", path)
    keep = ("train_seeds", "n_train", "val_seeds", "n_val", "epochs", "best_epoch", "lr", "seed", "train_seconds",
            "init")
    return net, {"file": str(path), **{k: meta[k] for k in keep if k in meta}}


def augment(x, gen):
    """x (B, 3, H, W) in [-0.5, 0.5]: one shift of up to 4 px per batch (edge padding),
    per-image brightness and per-channel gain."""
    import torch
    import torch.nn.functional as F

    B, _, H, W = x.shape
    pad = 4
    dx, dy = (int(v) for v in torch.randint(0, 2 * pad + 1, (2,), generator=gen))
    out = F.pad(x, (pad, pad, pad, pad), mode="replicate")[:, :, dy:dy + H, dx:dx + W] + 0.5
    gain = (0.8 + 0.4 * torch.rand(B, 1, 1, 1, generator=gen)) * (0.93 + 0.14 * torch.rand(B, 3, 1, 1, generator=gen))
    return (out * gain).clamp(0, 1) - 0.5


SYNTHETIC_PER_BATCH = 4
SYNTHETIC_VAL = 200


def synthetic_batch(k: int, gen, H: int = 120, W: int = 160):
    """k images (k, 3, H, W) in [-0.5, 0.5] that show no scene: a uniform colour, a
    gradient between two colours, coloured noise (fine or blurred) or a patchwork of
    colour blocks (one kind per image, seeded by `gen`)."""
    import torch
    import torch.nn.functional as F

    out = []
    for _ in range(k):
        kind = int(torch.randint(0, 4, (1,), generator=gen))
        c0 = torch.rand(3, 1, 1, generator=gen)
        if kind == 0:
            x = c0.expand(3, H, W) + 0.02 * torch.randn(3, H, W, generator=gen)
        elif kind == 1:
            c1 = torch.rand(3, 1, 1, generator=gen)
            a = float(torch.rand(1, generator=gen)) * 2 * np.pi
            yy, xx = torch.meshgrid(torch.linspace(-1, 1, H), torch.linspace(-1, 1, W), indexing="ij")
            t = ((np.cos(a) * xx + np.sin(a) * yy) * 0.5 + 0.5).clamp(0, 1)
            x = c0 * (1 - t) + c1 * t
        elif kind == 2:
            sigma = 0.05 + 0.4 * float(torch.rand(1, generator=gen))
            x = c0 + sigma * torch.randn(3, H, W, generator=gen)
            if float(torch.rand(1, generator=gen)) < 0.5:
                x = F.avg_pool2d(x[None], 5, stride=1, padding=2, count_include_pad=False)[0]
        else:
            gh, gw = (int(v) for v in torch.randint(2, 13, (2,), generator=gen))
            x = F.interpolate(torch.rand(1, 3, gh, gw, generator=gen), size=(H, W), mode="nearest")[0]
        out.append(x.clamp(0, 1) - 0.5)
    return torch.stack(out)


def tree_results(tree, p_yes: np.ndarray) -> list[tuple[str, float]]:
    """(leaf, confidence) per row of p_yes (N, Q)."""
    nodes = list(tree.nodes)
    out = []
    for row in p_yes:
        leaf, _, conf = tree.walk(p_yes=dict(zip(nodes, row)))
        out.append((leaf, conf))
    return out


def calibrate_confidence(tree, results: list[tuple[str, float]], truth: list[str]) -> dict:
    """The confidence threshold with the best held-out accuracy when labels below it count
    as `unknown` (ties: the lowest threshold). Returns the threshold and its accuracy."""
    grid = np.round(np.arange(0.0, 0.96, 0.05), 2)
    best = None
    for t in grid:
        acc = float(np.mean([(leaf if conf >= t else tree.unknown) == gt
                             for (leaf, conf), gt in zip(results, truth)]))
        if best is None or acc > best[1] + 1e-12:
            best = (float(t), acc)
    return {"min_confidence": best[0], "accuracy": best[1]}


def predict_tensor(net, x, q, batch: int = 128) -> np.ndarray:
    import torch

    net.eval()
    with torch.inference_mode():
        return np.concatenate([torch.sigmoid(net(x[i:i + batch], q)).numpy() for i in range(0, len(x), batch)])


def predict(net, images: np.ndarray, q, batch: int = 128) -> np.ndarray:
    """p_yes (N, Q) of uint8 images (N, H, W, 3), converted one batch at a time."""
    return np.concatenate([predict_tensor(net, to_tensor(images[i:i + batch]), q, batch)
                           for i in range(0, len(images), batch)])


def evaluate(tree, p_yes: np.ndarray, records: list[dict], p_synthetic: np.ndarray | None = None) -> dict:
    """Tree accuracy (leaf = the leaf of what is visible) on all images and by subset:
    task images (clean / occluded), images whose visible objects give no task (by the
    family they were drawn as), the synthetic no-scene images; per-question accuracy; and
    the calibrated confidence threshold."""
    results = tree_results(tree, p_yes)
    truth = [r["leaf"] for r in records]
    ok = np.array([a == b for (a, _), b in zip(results, truth)])
    task = np.array([r["leaf"] != tree.unknown for r in records])
    occluded = np.array([bool(r["occluder"]) and r["visible_fraction"] < 0.9 for r in records])

    def acc(mask, hits=ok):
        return {"n": int(mask.sum()), "accuracy": float(hits[mask].mean()) if mask.any() else None}

    out = {"all": acc(np.ones_like(ok)), "task_clean": acc(task & ~occluded), "task_occluded": acc(task & occluded),
           "no_task": acc(~task)}
    for fam in sorted({r.get("kind", "task") for r in records}):
        out[f"no_task_{fam}"] = acc(~task & np.array([r.get("kind", "task") == fam for r in records]))
    answers = np.array([[r["answers"][k] for k in tree.nodes] for r in records], dtype=bool)
    out["per_question"] = {k: float(v) for k, v in zip(tree.nodes, ((p_yes >= 0.5) == answers).mean(axis=0))}
    if p_synthetic is not None:
        syn = tree_results(tree, p_synthetic)
        syn_ok = np.array([leaf == tree.unknown for leaf, _ in syn])
        out["synthetic"] = acc(np.ones_like(syn_ok), syn_ok)
        results, truth = results + syn, truth + [tree.unknown] * len(syn)
    out["calibration"] = calibrate_confidence(tree, results, truth)
    return out


def train(*, data: list[Path], val: list[Path], epochs: int = 14, batch: int = 64, lr: float = LR,
          seed: int = 0, threads: int = 2, out: Path = WEIGHTS, card: Path | None = CARD,
          progress: bool = True, init: Path | None = None) -> dict:
    import torch
    from tqdm import tqdm

    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(max(1, int(threads)))
    tree = load_tree()
    if init is not None:  # before the data: a bad file fails in one line, at once
        net, init_meta = init_net(Path(init), tree)
    else:
        net, init_meta = build_net(ARCH), None
    t_load = time.perf_counter()
    tr = load_dataset(data, tree, split="train")
    va = load_dataset(val, tree, split="val")
    log.info("loaded %d train and %d val images in %.1f s", len(tr["images"]), len(va["images"]),
             time.perf_counter() - t_load)
    q_np = embed_questions(tree.questions)
    q = torch.from_numpy(q_np)
    opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=1e-5)
    steps_per_epoch = int(np.ceil(len(tr["images"]) / batch))
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=epochs * steps_per_epoch,
                                                pct_start=0.15)
    gen = torch.Generator().manual_seed(seed)
    val_synthetic = synthetic_batch(SYNTHETIC_VAL, torch.Generator().manual_seed(seed + 1_000_003))
    y_all = torch.from_numpy(tr["answers"])
    # Positives are rare (a question is "yes" for 1-2 of 10 scenes): weight them up.
    pos = y_all.mean(0).clamp(min=1e-3)
    pos_weight = ((1 - pos) / pos).sqrt()
    loss_fn = torch.nn.BCEWithLogitsLoss(pos_weight=pos_weight)
    best = None
    history = []
    if init_meta is not None:
        m0 = evaluate(tree, predict(net, va["images"], q), va["records"], predict_tensor(net, val_synthetic, q))
        init_meta["val"] = {k: m0[k] for k in ("all", "task_clean", "task_occluded", "no_task", "synthetic")}
        log.info("init %s: val tree accuracy %.4f before fine-tuning", init, m0["all"]["accuracy"])
    t0 = time.perf_counter()
    for epoch in range(epochs):
        net.train()
        order = torch.randperm(len(tr["images"]), generator=gen).numpy()
        total, count = 0.0, 0
        bar = tqdm(range(steps_per_epoch), desc=f"epoch {epoch + 1}/{epochs}", disable=not progress, unit="batch")
        for s in bar:
            idx = order[s * batch:(s + 1) * batch]
            x = torch.cat([augment(to_tensor(tr["images"][idx]), gen), synthetic_batch(SYNTHETIC_PER_BATCH, gen)])
            y = torch.cat([y_all[idx], torch.zeros(SYNTHETIC_PER_BATCH, y_all.shape[1])])
            loss = loss_fn(net(x, q), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(idx)
            count += len(idx)
            bar.set_postfix(loss=f"{total / count:.4f}")
        metrics = evaluate(tree, predict(net, va["images"], q), va["records"], predict_tensor(net, val_synthetic, q))
        history.append({"epoch": epoch + 1, "loss": total / count, "val_accuracy": metrics["all"]["accuracy"]})
        log.info("epoch %d: loss %.4f, val tree accuracy %.4f (task clean %s, occluded %s, no task %s, "
                 "synthetic %s)", epoch + 1, total / count, metrics["all"]["accuracy"],
                 metrics["task_clean"]["accuracy"], metrics["task_occluded"]["accuracy"],
                 metrics["no_task"]["accuracy"], metrics["synthetic"]["accuracy"])
        if best is None or metrics["all"]["accuracy"] >= best[0]:
            best = (metrics["all"]["accuracy"], epoch + 1, {k: v.detach().clone() for k, v in net.state_dict().items()},
                    metrics)
    train_s = time.perf_counter() - t0
    net.load_state_dict(best[2])
    net.eval()
    seeds_tr = sorted(int(r["seed"]) for r in tr["records"])
    seeds_va = sorted(int(r["seed"]) for r in va["records"])
    meta = {
        "train_seeds": seed_runs(seeds_tr), "n_train": len(seeds_tr),
        "val_seeds": seed_runs(seeds_va), "n_val": len(seeds_va),
        "epochs": epochs, "best_epoch": best[1], "batch": batch, "lr": lr, "seed": seed,
        "train_seconds": round(train_s, 1), "threads": threads, "val": best[3],
        "min_confidence": best[3]["calibration"]["min_confidence"],
        "torch": torch.__version__, "cpu": platform.processor() or platform.machine(),
        "recipes": dict(zip(tr["dirs"], tr["recipes"])),
    }
    if init_meta is not None:
        meta["init"] = init_meta
    save_weights(Path(out), net, tree.questions, q_np, meta)
    # A weights file inside the repository gets its sha256 recorded (models/weights.sha256),
    # or the loader would refuse the retrained shipped file; one outside is not checked.
    if (name := record_sha256(Path(out))) is not None:
        log.info("recorded the sha256 of %s in %s", name, SHA256_TABLE.relative_to(REPO))
    n_params = sum(p.numel() for p in net.parameters())
    meta["parameters"] = int(n_params)
    meta["file_bytes"] = Path(out).stat().st_size
    meta["history"] = history
    if card is not None:
        write_card(Path(card), meta, tr, va)
    return meta


def seed_runs(seeds: list[int]) -> list[list[int]]:
    """Contiguous runs [first, last] of sorted seeds."""
    runs = []
    for s in seeds:
        if runs and s == runs[-1][1] + 1:
            runs[-1][1] = s
        else:
            runs.append([s, s])
    return runs


def write_card(path: Path, meta: dict, tr: dict, va: dict) -> None:
    v = meta["val"]

    def ranges(runs):
        return ", ".join(f"{a} .. {b}" for a, b in runs)

    def recreate(sources):
        return "\n".join(f"    python app.py dataset --n {b - a + 1} --seed {a}"
                         f"{'' if recipe == 'in_distribution' else ' --recipe ' + recipe} --render-scale 0.5 "
                         f"--out {d}{'' if len(runs) == 1 else f'_{i}'}"
                         for d, recipe, runs in sources for i, (a, b) in enumerate(runs))

    def pct(m):
        return "n/a" if m["accuracy"] is None else f"{100 * m['accuracy']:.2f} % ({m['n']} images)"

    init = meta.get("init")
    if init:
        iv = init.get("val", {}).get("all", {"accuracy": None})
        fine_tune = f"""

**Fine-tuning**: these weights start from `{init['file']}` (trained from scratch on
{init.get('n_train', '?')} images, seeds {ranges(init.get('train_seeds', []))}, {init.get('epochs', '?')} epochs,
one-cycle LR max {init.get('lr', '?')}; the data above), fine-tuned on the directories below
(recipes: {', '.join(f'`{d}`: `{r}`' for d, r in meta['recipes'].items())}; `hard_cases` in
`vlm/g1/compose.py` says what it oversamples). Held-out tree accuracy of the starting weights on
this card's validation split: {pct(iv)}."""
        init_row = (f"\n| train (the starting weights) | {ranges(init.get('train_seeds', []))} "
                    f"| {init.get('n_train', '?')} |")
        init_cmd = f" --init {init['file']} --lr {meta['lr']}"
        init_note = "(the starting weights themselves are re-created as their own card says)\n"
    else:
        fine_tune = init_row = init_cmd = init_note = ""

    per_q = "\n".join(f"| `{k}` | {100 * a:.2f} % |" for k, a in v["per_question"].items())
    hist = ", ".join(f"{h['epoch']}: {100 * h['val_accuracy']:.1f} %" for h in meta["history"])
    fams = "\n".join(f"| no task in view, drawn as `{k[len('no_task_'):]}` | {pct(m)} |"
                     for k, m in v.items() if k.startswith("no_task_") and m["n"])
    text = f"""# Model card: g1_embedded (G1 tabletop yes/no VLM)

**File**: `models/vlm/g1_embedded.safetensors` ({meta['file_bytes'] / 1e6:.2f} MB, safetensors,
{meta['parameters']:,} parameters). Loaded by `vlm/embedded.py` (`EmbeddedBackend`).

**What it does**: answers the yes/no questions of `vlm/questions/g1.yaml` about a G1 head-camera
image. A small CNN (4 x 4 patch stem, two stride-2 stages, 40-80-112 channels, BatchNorm)
encodes the 160 x 120 image into 8 x 10 cells; the question is embedded with all-MiniLM-L6-v2
(384-d, precomputed for the tree's questions and stored in the file as `question_embeddings`);
the question drives 4 attention heads over the cells (keys include the cell's x, y position)
and a channel gate; an MLP on the pooled features and the question gives the logit of "yes".
The tree walk turns the answers into one of the nine task labels or `unknown` (label "",
confidence 0). A label whose confidence (product of the answer probabilities on the path)
is below **{meta['min_confidence']}** is not used (the threshold with the best held-out
accuracy, chosen on the validation split; stored in the file's metadata as `min_confidence`).

**What the questions mean**: each question is about objects in view (`yes_if` in the tree:
"is there a ripe tomato?", "is the right hand holding a tool?"), and its true answer in
the data is computed from the renderer's label image: an object with at least 400 pixels
(of 640 x 480) is visible; objects between 60 and 400 pixels are removed from the sample so no
sliver decides a label. The context of a task (the basket, the mat, the plates, a spill
beside the cup) is not part of any answer.

**Training data**: rendered by this repository (`app.py dataset`, scene-only renderer
`vlm/g1/render.py`, at 320 x 240, half the station camera's size, for speed; the model input
is 160 x 120 either way), composed by `vlm/g1/compose.py` (recipe `in_distribution`): one image per seed;
9 of 10 seeds a task scene, with its required objects (nominal place or moved anywhere on the
visible table), each context item kept with p 0.6 (some moved), 0-2 context items of other
scenes, p 0.3 another task's object (the tree's order then decides the label), every object
in one of 6 training variants (size, proportion, shade) or its nominal look, 0-3 clutter
objects (primitives and 47 textured pybullet_data meshes), p 0.3 an occluder hiding 25-85 %
of a required object; 1 of 10 seeds a negative (an empty table with clutter, a scene's context
without its task objects, or the head turned away from the table). A further 3,000 images
(seeds 1012000 .. 1014999) use the recipe `hard_negatives`: every second one a scene's context
with one of its two required objects (the egg without the bottle, the held fork without food),
added after the benchmark found those conditions weak. Viewpoint, placement and
arm pose from the scenarios' ranges x 1.5; 5 light presets; a wood-textured table. Each batch
also holds {SYNTHETIC_PER_BATCH} synthetic no-scene images (uniform colours, gradients, noise,
colour patchworks; every answer "no").{fine_tune}

| split | seeds | images |
| --- | --- | --- |{init_row}
| train{' (fine-tuning)' if init else ''} | {ranges(meta['train_seeds'])} | {meta['n_train']} |
| validation (held out) | {ranges(meta['val_seeds'])} | {meta['n_val']} (+ {SYNTHETIC_VAL} synthetic) |
| test (benchmark only, never trained on) | 3000000 .. 3999999 | see `benchmarks/perception.py` |

Directories: {', '.join(f'`{d}`' for d in tr['dirs'])} (train), {', '.join(f'`{d}`' for d in va['dirs'])} (val).

**{'Fine-tuning' if init else 'Training'}**: {meta['epochs']} epochs, batch {meta['batch']} \
(+ {SYNTHETIC_PER_BATCH} synthetic), Adam,
one-cycle LR max {meta['lr']}, seed {meta['seed']}, deterministic torch algorithms, {meta['threads']} CPU
threads ({meta['cpu']}, torch {meta['torch']}); **{meta['train_seconds'] / 60:.1f} min** of training
(rendering the data not included). Best epoch by held-out tree accuracy: {meta['best_epoch']}.
Validation accuracy per epoch: {hist}.

**Held-out accuracy** (validation seeds; truth = the tree's leaf over the visible objects):

| subset | accuracy |
| --- | --- |
| all | {pct(v['all'])} |
| task in view, no occluder | {pct(v['task_clean'])} |
| task in view, partially occluded | {pct(v['task_occluded'])} |
| no task in view (must end in `unknown`) | {pct(v['no_task'])} |
{fams}
| synthetic no-scene images | {pct(v['synthetic'])} |
| with the calibrated threshold {meta['min_confidence']} (abstaining counts as `unknown`) \
| {100 * v['calibration']['accuracy']:.2f} % |

Per question (answer right, every image):

| node | accuracy |
| --- | --- |
{per_q}

**Benchmark**: `benchmarks/perception.py` (test seeds, 640 x 480 renders like the station's,
suites built to break the model: context removed / swapped / alone, unseen textured
distractors, unseen variants, blank, noise, another robot's images); the figures are in
benchmarks/README.md.

**Limits**: trained only on this repository's rendered scenes (nine tasks, Drake's VTK renderer,
one table, one room); it is not a general VLM and says nothing useful about real photographs.
It knows the fifteen object kinds of `models/objects/` in the sizes and shades its variants
span; an object of a task kind in a very different shape or colour (a yellow tomato, a
square plate) is outside what it has seen. Objects it has never seen are meant to end in
`unknown`; the benchmark's unseen-distractor suites measure how often they do. Several task
objects in view are resolved by the tree's order, not by what the user wants.

Re-create (the same seeds give the same images; training is seeded and uses torch's
deterministic algorithms, but bit-identical weights across machines were not checked):

{recreate(tr['sources'])}
{recreate(va['sources'])}
    python app.py train --data {' '.join(tr['dirs'])} --val {' '.join(va['dirs'])} --epochs {meta['epochs']} \\
        --batch {meta['batch']} --seed {meta['seed']}{init_cmd}
{init_note}"""
    path.write_text(text)
