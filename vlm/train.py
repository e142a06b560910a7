"""Training the embedded model (`app.py train`): seeded, deterministic, CPU.

Every image is trained on every question of the tree at once (multi-label binary
cross-entropy over the question table; the ground truth is the dataset's `answers`).
Augmentation (seeded): a shift of up to 4 px (edge padding, one per batch), brightness
x U(0.8, 1.2) and per-channel gain x U(0.93, 1.07) per image. No flips: left and right
mean different hands. Adam, cosine learning rate, the epoch with the best held-out tree
accuracy is kept. Writes the weights (safetensors) and the model card.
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
from vlm.embedded import (
    ARCH,
    WEIGHTS,
    build_net,
    embed_questions,
    save_weights,
    to_tensor,
)
from vlm.g1.seeds import RANGES, split_of
from vlm.tree import load_tree

log = logging.getLogger(__name__)

CARD = WEIGHTS.parent / "MODEL_CARD.md"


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
            "dirs": [str(d) for d in dirs]}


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


def tree_labels(tree, p_yes: np.ndarray) -> list[str]:
    """Leaf key per row of p_yes (N, Q)."""
    nodes = list(tree.nodes)
    return [tree.walk(p_yes=dict(zip(nodes, row)))[0] for row in p_yes]


def predict(net, images: np.ndarray, q, batch: int = 128) -> np.ndarray:
    import torch

    net.eval()
    out = []
    with torch.inference_mode():
        for i in range(0, len(images), batch):
            out.append(torch.sigmoid(net(to_tensor(images[i:i + batch]), q)).numpy())
    return np.concatenate(out)


def evaluate(tree, p_yes: np.ndarray, records: list[dict]) -> dict:
    """Tree accuracy (leaf = the scene's leaf) on all, clean, occluded and none images,
    and per-question accuracy."""
    leaves = tree_labels(tree, p_yes)
    truth = [tree.leaf_for(r["scene"].split("/", 1)[-1]) for r in records]
    ok = np.array([a == b for a, b in zip(leaves, truth)])
    none = np.array([r["scene"] == "none" for r in records])
    occluded = np.array([bool(r["occluder"]) and r["visible_fraction"] < 0.9 for r in records])
    clean = ~none & ~occluded

    def acc(mask):
        return {"n": int(mask.sum()), "accuracy": float(ok[mask].mean()) if mask.any() else None}

    answers = np.array([[r["answers"][k] for k in tree.nodes] for r in records], dtype=bool)
    per_q = ((p_yes >= 0.5) == answers).mean(axis=0)
    return {"all": acc(np.ones_like(ok)), "clean": acc(clean), "occluded": acc(occluded), "none": acc(none),
            "per_question": {k: float(v) for k, v in zip(tree.nodes, per_q)}}


def train(*, data: list[Path], val: list[Path], epochs: int = 14, batch: int = 64, lr: float = 2e-3,
          seed: int = 0, threads: int = 2, out: Path = WEIGHTS, card: Path | None = CARD,
          progress: bool = True) -> dict:
    import torch
    from tqdm import tqdm

    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(max(1, int(threads)))
    tree = load_tree()
    t_load = time.perf_counter()
    tr = load_dataset(data, tree, split="train")
    va = load_dataset(val, tree, split="val")
    log.info("loaded %d train and %d val images in %.1f s", len(tr["images"]), len(va["images"]),
             time.perf_counter() - t_load)
    q_np = embed_questions(tree.questions)
    q = torch.from_numpy(q_np)
    net = build_net(ARCH)
    opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=1e-5)
    steps_per_epoch = int(np.ceil(len(tr["images"]) / batch))
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=epochs * steps_per_epoch,
                                                pct_start=0.15)
    gen = torch.Generator().manual_seed(seed)
    y_all = torch.from_numpy(tr["answers"])
    # Positives are rare (a question is "yes" for 1-2 of 10 scenes): weight them up.
    pos = y_all.mean(0).clamp(min=1e-3)
    pos_weight = ((1 - pos) / pos).sqrt()
    loss_fn = torch.nn.BCEWithLogitsLoss(pos_weight=pos_weight)
    best = None
    history = []
    t0 = time.perf_counter()
    for epoch in range(epochs):
        net.train()
        order = torch.randperm(len(tr["images"]), generator=gen).numpy()
        total, count = 0.0, 0
        bar = tqdm(range(steps_per_epoch), desc=f"epoch {epoch + 1}/{epochs}", disable=not progress, unit="batch")
        for s in bar:
            idx = order[s * batch:(s + 1) * batch]
            x = augment(to_tensor(tr["images"][idx]), gen)
            y = y_all[idx]
            loss = loss_fn(net(x, q), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss) * len(idx)
            count += len(idx)
            bar.set_postfix(loss=f"{total / count:.4f}")
        metrics = evaluate(tree, predict(net, va["images"], q), va["records"])
        history.append({"epoch": epoch + 1, "loss": total / count, "val_accuracy": metrics["all"]["accuracy"]})
        log.info("epoch %d: loss %.4f, val tree accuracy %.4f (clean %.4f, occluded %s, none %s)",
                 epoch + 1, total / count, metrics["all"]["accuracy"], metrics["clean"]["accuracy"],
                 metrics["occluded"]["accuracy"], metrics["none"]["accuracy"])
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
        "torch": torch.__version__, "cpu": platform.processor() or platform.machine(),
    }
    save_weights(Path(out), net, tree.questions, q_np, meta)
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

    def recreate(runs, name):
        return "\n".join(f"    python app.py dataset --n {b - a + 1} --seed {a} --out data/vlm/{name}{i}"
                         for i, (a, b) in enumerate(runs))

    def pct(m):
        return "n/a" if m["accuracy"] is None else f"{100 * m['accuracy']:.2f} % ({m['n']} images)"

    per_q = "\n".join(f"| `{k}` | {100 * a:.2f} % |" for k, a in v["per_question"].items())
    hist = ", ".join(f"{h['epoch']}: {100 * h['val_accuracy']:.1f} %" for h in meta["history"])
    text = f"""# Model card: g1_embedded (G1 tabletop yes/no VLM)

**File**: `models/vlm/g1_embedded.safetensors` ({meta['file_bytes'] / 1e6:.2f} MB, safetensors,
{meta['parameters']:,} parameters). Loaded by `vlm/embedded.py` (`EmbeddedBackend`).

**What it does**: answers the yes/no questions of `vlm/questions/g1.yaml` about a G1 head-camera
image. A small CNN (4 x 4 patch stem, two stride-2 stages, 32-48-64 channels, BatchNorm)
encodes the 160 x 120 image into 8 x 10 cells; the question is embedded with all-MiniLM-L6-v2
(384-d, precomputed for the tree's questions and stored in the file as `question_embeddings`);
the question drives 4 attention heads over the cells (keys include the cell's x, y position)
and a channel gate; an MLP on the pooled features and the question gives the logit of "yes". The tree walk turns the answers into one of the nine task
labels or `unknown` (label "", confidence 0).

**Training data**: rendered by this repository (`app.py dataset`, fast scene-only renderer
`vlm/g1/render.py`, identical pixels to the station's head camera for the same instance and light):
the nine scenes of `scenarios/g1/` and `none` (empty table or only distractors), one image per
seed, scene = seed mod 10; viewpoint, object placement and arm pose from the scenarios'
randomization ranges x 1.5; 5 light presets; 0-3 distractor objects; 30 % of the task images with
an occluder stood in front of one task object, placed to hide 15-75 % of its pixels (measured
with label images; the visible fraction is in labels.jsonl).

| split | seeds | images |
| --- | --- | --- |
| train | {ranges(meta['train_seeds'])} | {meta['n_train']} |
| validation (held out) | {ranges(meta['val_seeds'])} | {meta['n_val']} |
| test (benchmark only, never trained on) | 3000000 .. 3999999 | see `benchmarks/perception.py` |

Directories: {', '.join(f'`{d}`' for d in tr['dirs'])} (train), {', '.join(f'`{d}`' for d in va['dirs'])} (val).

**Training**: {meta['epochs']} epochs, batch {meta['batch']}, Adam, one-cycle LR max {meta['lr']}, seed
{meta['seed']}, deterministic torch algorithms, {meta['threads']} CPU threads ({meta['cpu']}, torch
{meta['torch']}); **{meta['train_seconds'] / 60:.1f} min** of training (rendering the data not
included). Best epoch by held-out tree accuracy: {meta['best_epoch']}.
Validation accuracy per epoch: {hist}.

**Held-out accuracy** (validation seeds, tree leaf = the scene's leaf):

| subset | accuracy |
| --- | --- |
| all | {pct(v['all'])} |
| clean (no occluder) | {pct(v['clean'])} |
| partially occluded | {pct(v['occluded'])} |
| none (no known task: must end in `unknown`) | {pct(v['none'])} |

Per question (answer right, every image):

| node | accuracy |
| --- | --- |
{per_q}

The strict benchmark (task AND impedance entry AND gripper entry right, through retrieval) on
unseen test seeds is `benchmarks/perception.py`.

**Limits**: trained only on this repository's rendered scenes (nine tasks, Drake's VTK renderer);
it is not a general VLM and says nothing useful about real photographs or other scenes. Objects
it has never seen are meant to end in `unknown`, but only the distractor shapes in
`vlm/g1/render.py` were seen as negatives.

Re-create (the same seeds give the same images; training is seeded and uses torch's
deterministic algorithms, but bit-identical weights across machines were not checked):

{recreate(meta['train_seeds'], 'train')}
{recreate(meta['val_seeds'], 'val')}
    python app.py train --data data/vlm/train* --val data/vlm/val* --epochs {meta['epochs']} --seed {meta['seed']}
"""
    path.write_text(text)
