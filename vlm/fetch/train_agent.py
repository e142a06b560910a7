"""Training the embedded OWMM agent (`app.py train-agent`): seeded, deterministic, CPU.

Input: dataset directories of vlm/fetch/dataset.py (shards of decisions: 9 images at
160 x 120, instruction, history, outcomes, gold action / frame / box / box_image). The
held-out split is either other directories (`val`) or the last `holdout` fraction of the
training episodes by seed; an episode seed in both splits is an error.

MiniLM (frozen) embeds every distinct string once before training (the N_TEXT fields of
embedded_agent.text_fields). Batches are built from chunks of at most CHUNK decisions of one
episode, so an episode's 8 scene frames are encoded once per batch, not once per decision.
Losses: action cross-entropy (all decisions); frame cross-entropy over the 8 frames
(search_scene_frame decisions); box (nav_to_point / pick / place, on the gold reference image
with the gold action): cross-entropy of the grid cell holding the box centre + L1 of the
cell's box (normalised 0..1 coordinates) + GIoU. Augmentation that leaves every label valid:
per-image brightness x U(0.75, 1.25), per-channel gain x U(0.9, 1.1), Gaussian noise
(sigma 0.01); no flips or shifts (they would move the boxes); and NAME_DROPOUT of the
decisions get the generic name phrases of an instruction the agent cannot parse. Adam, one-cycle learning rate;
the epoch with the best held-out decision accuracy is kept. `max_hours` stops training after
the batch that crosses it (the held-out pass and the write still happen).

Outputs, written only at the end, atomically: the weights (safetensors, provenance and
held-out numbers in the metadata, embedded_agent.py) and the model card (Markdown).
Held-out numbers: action accuracy (and per gold action), frame accuracy (search decisions),
box IoU and centre error in 0..1000 units (box decisions, gold action and reference), the
share of box decisions with IoU >= 0.5, decision accuracy (action right and frame right /
IoU >= 0.5), and how often the reference parsed from the history agrees with the gold one.
"""
from __future__ import annotations

import json
import logging
import os
import platform
import time
from pathlib import Path

import numpy as np

from common.errors import UserError
from common.paths import REPO
from common.weights import TABLE as SHA256_TABLE
from common.weights import record as record_sha256
from vlm.fetch.dataset import IMAGE_SIZE, NUM_FRAMES, iter_shards, read_manifest
from vlm.fetch.embedded_agent import (
    ACTIONS,
    ARCH,
    CARD,
    WEIGHTS,
    build_net,
    decode_boxes,
    history_features,
    reference_image,
    save_weights,
    text_fields,
    to_tensor,
)
from vlm.fetch.metrics import IOU_THRESHOLD, iou

log = logging.getLogger(__name__)

CHUNK = 16  # decisions of one episode per chunk
# Share of training decisions whose object / target-receptacle phrases are replaced by the
# generic words an agent falls back to when it cannot parse the instruction's wording
# (embedded_agent.parse_instruction): the agent must then find the frame and the box from
# the whole-instruction embedding, as it must for a phrasing no generator template uses.
NAME_DROPOUT = 0.2
_UNPARSEABLE = "\x00"  # matches no instruction pattern -> FALLBACK_NAMES
BOX_L1, BOX_GIOU, BOX_CELL = 5.0, 1.0, 1.0  # box loss weights


# -- data -----------------------------------------------------------------------------------------
def load_data(dirs) -> dict:
    """All decisions of the dataset directories in memory (images stay uint8)."""
    frames, ego, ep, perm, samples, episodes, manifests = [], [], [], [], [], [], []
    n_ep = 0
    for d in dirs:
        d = Path(d)
        m = read_manifest(d)
        if list(m.get("image_size", [])) != list(IMAGE_SIZE):
            raise UserError(f"{d / 'manifest.json'}: image_size {m.get('image_size')} "
                            f"is not the agent's {list(IMAGE_SIZE)}")
        manifests.append({"dir": str(d), "episodes": m.get("episodes"), "decisions": m.get("decisions"),
                          "split": m.get("split"), "generator": m.get("generator", {})})
        for shard in iter_shards(d):
            frames.append(shard.frames)
            ego.append(shard.ego)
            ep.append(shard.episode.astype(np.int64) + n_ep)
            perm.append(shard.perm.astype(np.int64))
            samples.extend(shard.samples)
            episodes.extend(shard.episodes)
            n_ep += len(shard.episodes)
    if not samples:
        raise UserError(f"no decisions in {', '.join(map(str, dirs))}")
    keep = np.array([s.get("action") in ACTIONS for s in samples])
    if not keep.all():  # the expert's reply was invalid (action ""): nothing to learn from
        log.warning("%s: skipped %d decisions without a valid gold action", ", ".join(map(str, dirs)),
                    int((~keep).sum()))
    rows = np.nonzero(keep)[0]
    if not len(rows):
        raise UserError(f"no decision with a valid gold action in {', '.join(map(str, dirs))}")
    return {"frames": np.concatenate(frames), "ego": np.concatenate(ego)[rows], "ep": np.concatenate(ep)[rows],
            "perm": np.concatenate(perm)[rows], "samples": [samples[i] for i in rows], "episodes": episodes,
            "manifests": manifests, "dirs": [str(d) for d in dirs]}


def subset(data: dict, keep_episode: np.ndarray) -> dict:
    """The decisions of the episodes where keep_episode is True (episodes renumbered)."""
    new_id = np.cumsum(keep_episode) - 1
    rows = np.nonzero(keep_episode[data["ep"]])[0]
    out = dict(data)
    out.update(frames=data["frames"][keep_episode], ego=data["ego"][rows], ep=new_id[data["ep"][rows]],
               perm=data["perm"][rows], samples=[data["samples"][i] for i in rows],
               episodes=[e for e, k in zip(data["episodes"], keep_episode) if k])
    return out


def split_holdout(data: dict, fraction: float) -> tuple[dict, dict]:
    """(train, val): val = the episodes with the highest seeds, `fraction` of them (>= 1)."""
    seeds = np.array([int(e["seed"]) for e in data["episodes"]])
    n_val = max(1, round(fraction * len(seeds)))
    if n_val >= len(seeds):
        raise UserError(f"--holdout {fraction}: leaves no training episode ({len(seeds)} episodes)")
    val = np.zeros(len(seeds), bool)
    val[np.argsort(seeds, kind="stable")[-n_val:]] = True
    return subset(data, ~val), subset(data, val)


def labels(data: dict) -> dict:
    """Per-decision targets and parsed history: action, frame (0-based, -1), box (0..1,
    NaN), box_image, parsed reference, history features."""
    s = data["samples"]
    act = np.array([ACTIONS.index(x["action"]) for x in s], np.int64)
    frame = np.array([int(x.get("frame") or 0) - 1 for x in s], np.int64)
    box = np.full((len(s), 4), np.nan, np.float32)
    box_image = np.array([int(x.get("box_image", -1)) for x in s], np.int64)
    for i, x in enumerate(s):
        if x.get("box") is not None:
            box[i] = np.asarray(x["box"], np.float32) / 1000.0
    hist = np.stack([history_features(x.get("outcomes", ())) for x in s])
    ref = np.array([reference_image(x.get("outcomes", ())) for x in s], np.int64)
    has_box = (act != 0) & np.isfinite(box).all(1) & (box_image >= 0) & (box_image <= NUM_FRAMES)
    has_frame = (act == 0) & (frame >= 0) & (frame < NUM_FRAMES)
    return {"action": act, "frame": frame, "box": box, "box_image": box_image, "ref": ref, "hist": hist,
            "has_box": has_box, "has_frame": has_frame}


def embed_strings(datasets: list[dict]) -> None:
    """Adds `text_idx` (N, N_TEXT) to each dataset and returns nothing; the shared table
    of embeddings goes into datasets[0]['text_table'] (and the others)."""
    from rag.embedder import Embedder

    fields = [[text_fields(x.get("instruction", ""), x.get("history", ""), x.get("outcomes", ()))
               for x in d["samples"]] for d in datasets]
    # The same decisions as an agent sees them when the instruction's wording is not one it
    # can parse (the generic words of FALLBACK_NAMES): the NAME_DROPOUT augmentation.
    unparsed = [[text_fields(_UNPARSEABLE, "", x.get("outcomes", ()))[2:] for x in d["samples"]] for d in datasets]
    strings = sorted({t for f in fields + unparsed for row in f for t in row})
    t0 = time.perf_counter()
    table = Embedder().encode(strings, batch_size=128) if strings else np.zeros((0, ARCH["text_dim"]), np.float32)
    log.info("embedded %d distinct strings with MiniLM in %.1f s", len(strings), time.perf_counter() - t0)
    index = {t: i for i, t in enumerate(strings)}
    for d, f, u in zip(datasets, fields, unparsed):
        d["text_idx"] = np.array([[index[t] for t in row] for row in f], np.int64)
        d["names_unparsed_idx"] = np.array([[index[t] for t in row] for row in u], np.int64).reshape(-1, 2)
        d["text_table"] = table


def make_batches(data: dict, batch: int, rng: np.random.Generator | None) -> list[np.ndarray]:
    """Rows of each batch: chunks of <= CHUNK decisions of one episode, grouped up to `batch`
    decisions (shuffled when rng is given)."""
    chunks = []
    for e in np.unique(data["ep"]):
        rows = np.nonzero(data["ep"] == e)[0]
        if rng is not None:
            rows = rng.permutation(rows)
        chunks.extend(rows[i:i + CHUNK] for i in range(0, len(rows), CHUNK))
    if rng is not None:
        chunks = [chunks[i] for i in rng.permutation(len(chunks))]
    out, cur = [], []
    for c in chunks:
        if cur and sum(len(x) for x in cur) + len(c) > batch:
            out.append(np.concatenate(cur))
            cur = []
        cur.append(c)
    if cur:
        out.append(np.concatenate(cur))
    return out


def augment(x, gen):
    """Colour jitter that leaves every label valid: brightness, channel gain, noise."""
    import torch

    M = x.shape[0]
    gain = (0.75 + 0.5 * torch.rand(M, 1, 1, 1, generator=gen)) * (0.9 + 0.2 * torch.rand(M, 3, 1, 1, generator=gen))
    noise = 0.01 * torch.randn(x.shape, generator=gen)
    return ((x + 0.5) * gain + noise).clamp(0, 1) - 0.5


def collate(data: dict, lab: dict, rows: np.ndarray, gen=None) -> dict:
    """Tensors for one batch: the unique images (the episodes' frames, then the ego views)
    and indices into them."""
    import torch

    eps, ep_pos = np.unique(data["ep"][rows], return_inverse=True)
    E, B = len(eps), len(rows)
    images = np.concatenate([data["frames"][eps].reshape(-1, *data["frames"].shape[2:]), data["ego"][rows]])
    x = to_tensor(images)
    if gen is not None:
        x = augment(x, gen)
    frame_idx = ep_pos[:, None] * NUM_FRAMES + data["perm"][rows]  # (B, 8)
    ego_idx = E * NUM_FRAMES + np.arange(B)
    bi = lab["box_image"][rows]
    ref_idx = np.where(bi > 0, frame_idx[np.arange(B), np.clip(bi - 1, 0, NUM_FRAMES - 1)], ego_idx)
    idx = data["text_idx"][rows]
    if gen is not None and NAME_DROPOUT > 0:  # some decisions without the parsed names
        drop = (torch.rand(B, generator=gen) < NAME_DROPOUT).numpy()
        idx = idx.copy()
        idx[drop, 2:] = data["names_unparsed_idx"][rows][drop]
    text = data["text_table"][idx].reshape(B, -1)
    onehot = np.eye(len(ACTIONS), dtype=np.float32)[lab["action"][rows]]
    t = torch.from_numpy
    return {"x": x, "frame_idx": t(frame_idx), "ego_idx": t(ego_idx), "ref_idx": t(ref_idx),
            "text": t(np.ascontiguousarray(text)), "hist": t(lab["hist"][rows]), "onehot": t(onehot),
            "ref_flag": t((bi > 0).astype(np.float32)), "action": t(lab["action"][rows]),
            "frame": t(lab["frame"][rows]), "box": t(lab["box"][rows]), "has_box": t(lab["has_box"][rows]),
            "has_frame": t(lab["has_frame"][rows])}


def giou(a, b):
    """Generalised IoU of (N, 4) boxes (x1, y1, x2, y2) -> (N,), and the plain IoU."""
    import torch

    area_a = (a[:, 2] - a[:, 0]).clamp(min=0) * (a[:, 3] - a[:, 1]).clamp(min=0)
    area_b = (b[:, 2] - b[:, 0]).clamp(min=0) * (b[:, 3] - b[:, 1]).clamp(min=0)
    lt, rb = torch.max(a[:, :2], b[:, :2]), torch.min(a[:, 2:], b[:, 2:])
    inter = (rb - lt).clamp(min=0).prod(1)
    union = area_a + area_b - inter
    iou = inter / union.clamp(min=1e-9)
    hull = (torch.max(a[:, 2:], b[:, 2:]) - torch.min(a[:, :2], b[:, :2])).clamp(min=0).prod(1)
    return iou - (hull - union) / hull.clamp(min=1e-9), iou


def forward(net, b: dict) -> dict:
    """Outputs for one collated batch (boxes with the gold action and reference)."""
    f2, f3 = net.encode(b["x"])
    t = net.embed_text(b["text"], b["hist"])
    out = {"action": net.action_logits(f3[b["ego_idx"]], t, b["hist"]),
           "frame": net.frame_logits(f3[b["frame_idx"]], t, b["text"])}
    m = b["has_box"]
    if bool(m.any()):
        r = b["ref_idx"][m]
        out["box_map"] = net.box_map(f2[r], f3[r], t[m], b["onehot"][m], b["ref_flag"][m])
    return out


def gold_cells(box, gh: int, gw: int):

    cx, cy = (box[:, 0] + box[:, 2]) / 2, (box[:, 1] + box[:, 3]) / 2
    j = (cx * gw).floor().clamp(0, gw - 1).long()
    i = (cy * gh).floor().clamp(0, gh - 1).long()
    return i * gw + j


def losses(out: dict, b: dict) -> dict:
    import torch.nn.functional as F

    zero = out["action"].sum() * 0
    parts = {"action": F.cross_entropy(out["action"], b["action"])}
    mf = b["has_frame"]
    parts["frame"] = F.cross_entropy(out["frame"][mf], b["frame"][mf]) if bool(mf.any()) else zero
    if "box_map" in out:
        gold = b["box"][b["has_box"]]
        bm = out["box_map"]
        cells = gold_cells(gold, bm.shape[2], bm.shape[3])
        parts["cell"] = F.cross_entropy(bm[:, 0].flatten(1), cells)
        pred, _ = decode_boxes(bm, cells)
        parts["l1"] = (pred - gold).abs().mean()
        parts["giou"] = (1 - giou(pred, gold)[0]).mean()
    else:
        parts.update(cell=zero, l1=zero, giou=zero)
    parts["total"] = (parts["action"] + parts["frame"] + BOX_CELL * parts["cell"] + BOX_L1 * parts["l1"]
                      + BOX_GIOU * parts["giou"])
    return parts


def _centre(box):
    import torch

    return torch.stack([(box[:, 0] + box[:, 2]) / 2, (box[:, 1] + box[:, 3]) / 2], 1)


def evaluate(net, data: dict, lab: dict, batch: int) -> dict:
    """Held-out numbers (see the module docstring) and the mean losses."""
    import torch

    net.eval()
    n = len(data["samples"])
    act_pred = np.zeros(n, np.int64)
    frame_pred = np.full(n, -1, np.int64)
    iou = np.full(n, np.nan)
    centre = np.full(n, np.nan)
    loss_sum, loss_n = {}, 0
    with torch.inference_mode():
        for rows in make_batches(data, batch, None):
            b = collate(data, lab, rows)
            out = forward(net, b)
            for k, v in losses(out, b).items():
                loss_sum[k] = loss_sum.get(k, 0.0) + float(v) * len(rows)
            loss_n += len(rows)
            act_pred[rows] = out["action"].argmax(1).numpy()
            frame_pred[rows] = out["frame"].argmax(1).numpy()
            if "box_map" in out:
                pred, _ = decode_boxes(out["box_map"])
                gold = b["box"][b["has_box"]]
                r = rows[b["has_box"].numpy()]
                iou[r] = giou(pred, gold)[1].numpy()
                centre[r] = (1000 * (_centre(pred) - _centre(gold)).norm(dim=1)).numpy()
    act = lab["action"]
    mf, mb = lab["has_frame"], lab["has_box"]
    frame_ok = frame_pred == lab["frame"]
    ok = (act_pred == act) & np.where(act == 0, frame_ok, np.nan_to_num(iou, nan=0.0) >= 0.5)
    nav = act == 1
    ref_agree = float(np.mean(lab["ref"][nav] == lab["box_image"][nav])) if nav.any() else None

    def mean(v, m):
        return float(np.mean(v[m])) if m.any() else None

    per_action = {a: {"n": int((act == i).sum()), "accuracy": mean(act_pred == act, act == i),
                      "box_iou": mean(np.nan_to_num(iou), mb & (act == i)) if i else None}
                  for i, a in enumerate(ACTIONS)}
    return {"n": n, "action_accuracy": float(np.mean(act_pred == act)), "per_action": per_action,
            "frame_accuracy": mean(frame_ok, mf), "n_frame": int(mf.sum()),
            "box_iou": mean(np.nan_to_num(iou), mb), "box_iou50": mean(np.nan_to_num(iou) >= 0.5, mb),
            "box_centre_error": float(np.nanmedian(centre[mb])) if mb.any() else None,
            "box_centre_error_mean": mean(np.nan_to_num(centre, nan=1414.0), mb), "n_box": int(mb.sum()),
            "decision_accuracy": float(np.mean(ok)), "reference_parse_agreement": ref_agree,
            "loss": {k: v / max(1, loss_n) for k, v in loss_sum.items()}}


def agent_check(net, data: dict, max_episodes: int = 20) -> dict:
    """The whole agent (EmbeddedAgent.decide on Observations rebuilt from held-out decisions,
    the images upsampled 4x to the camera's 640 x 480 so the run-time downscale is timed too;
    episodes in order, one torch thread): replies the strict parser accepts, action / frame /
    box IoU >= 0.5 right end to end (the box reference parsed from the history), ms per
    decision."""
    import torch

    from vlm.fetch.embedded_agent import EmbeddedAgent
    from vlm.fetch.observation import FrameView, make_observation
    from vlm.fetch.owmm_schema import parse_reply

    threads = torch.get_num_threads()
    agent = EmbeddedAgent(net=net, arch=ARCH, meta={}, path=Path("<training>"), threads=1)
    agent.warm_up()
    up = lambda im: np.repeat(np.repeat(im, 4, axis=0), 4, axis=1)  # noqa: E731
    ms, first, parsed_ok, action_ok, ok = [], [], 0, 0, 0
    episodes = list(dict.fromkeys(data["ep"].tolist()))[:max_episodes]
    rows = [i for e in episodes for i in np.nonzero(data["ep"] == e)[0]]
    for i in rows:
        s = data["samples"][i]
        frames = data["frames"][data["ep"][i]][data["perm"][i]]
        obs = make_observation(step=int(s.get("step", 1)), instruction=s.get("instruction", ""),
                               frames=[FrameView(index=k + 1, rgb=up(f)) for k, f in enumerate(frames)],
                               rgb=up(data["ego"][i]), depth=np.ones((480, 640), np.float32),
                               outcomes=s.get("outcomes", ()), summaries=s.get("summaries", ()))
        t0 = time.perf_counter()
        reply = agent.decide(obs)
        dt = 1e3 * (time.perf_counter() - t0)
        (first if i == rows[0] or data["ep"][i] != data["ep"][i - 1] else ms).append(dt)
        p = parse_reply(reply)
        parsed_ok += p.ok
        if p.ok and p.action == s["action"]:
            action_ok += 1
            if p.action == "search_scene_frame":
                ok += p.frame == int(s["frame"])
            else:
                ok += iou(p.box, s["box"]) >= IOU_THRESHOLD
    torch.set_num_threads(threads)
    n = len(rows)
    every = first + ms
    return {"n": n, "episodes": len(episodes), "parse_ok": parsed_ok / max(1, n),
            "action_accuracy": action_ok / max(1, n), "decision_accuracy": ok / max(1, n),
            "ms_median": float(np.median(every)), "ms_p90": float(np.percentile(every, 90)),
            "ms_max": float(np.max(every)), "ms_first_of_episode": float(np.median(first))}


def train(*, data: list[Path], val: list[Path] | None = None, holdout: float | None = None, epochs: int = 12,
          batch: int = 64, lr: float = 2e-3, seed: int = 0, threads: int = 2, out: Path = WEIGHTS,
          card: Path | None = CARD, max_hours: float | None = None, command: str | None = None) -> dict:
    import torch

    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(max(1, int(threads)))
    t_load = time.perf_counter()
    tr = load_data(data)
    if val:
        va = load_data(val)
    elif holdout:
        tr, va = split_holdout(tr, holdout)
    else:
        raise UserError("train-agent: give --val DIR or --holdout FRACTION")
    common = {int(e["seed"]) for e in tr["episodes"]} & {int(e["seed"]) for e in va["episodes"]}
    if common:
        raise UserError(f"{', '.join(map(str, val or data))}: {len(common)} episode seed(s) are in both the training "
                        f"and the held-out data (e.g. {min(common)})")
    embed_strings([tr, va])
    lt, lv = labels(tr), labels(va)
    log.info("loaded %d train decisions (%d episodes), %d held-out (%d episodes) in %.1f s", len(tr["samples"]),
             len(tr["episodes"]), len(va["samples"]), len(va["episodes"]), time.perf_counter() - t_load)
    net = build_net(ARCH)
    opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=1e-5)
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(seed)
    steps = len(make_batches(tr, batch, None))
    total_steps = max(2, epochs * steps)  # the batch count varies a little with the shuffle
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=total_steps, pct_start=0.15)
    best, history, stopped = None, [], False
    t0 = time.perf_counter()
    for epoch in range(epochs):
        net.train()
        sums, count = {}, 0
        for rows in make_batches(tr, batch, rng):
            b = collate(tr, lt, rows, gen)
            parts = losses(forward(net, b), b)
            opt.zero_grad()
            parts["total"].backward()
            opt.step()
            if sched.last_epoch < total_steps - 1:
                sched.step()
            for k, v in parts.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach()) * len(rows)
            count += len(rows)
            if max_hours is not None and time.perf_counter() - t0 > 3600 * max_hours:
                stopped = True
                break
        m = evaluate(net, va, lv, batch)
        row = {"epoch": epoch + 1, "train_loss": {k: v / count for k, v in sums.items()}, "val_loss": m["loss"],
               "val_action": m["action_accuracy"], "val_frame": m["frame_accuracy"], "val_iou": m["box_iou"],
               "val_centre_error": m["box_centre_error"], "val_decision": m["decision_accuracy"],
               "seconds": round(time.perf_counter() - t0, 1)}
        history.append(row)
        log.info("epoch %d: train loss %.4f, val loss %.4f, val action %.3f, frame %s, box IoU %s, centre error %s, "
                 "decision %.3f (%.0f s)", epoch + 1, row["train_loss"]["total"], m["loss"]["total"],
                 m["action_accuracy"], _f(m["frame_accuracy"]), _f(m["box_iou"]), _f(m["box_centre_error"], 1),
                 m["decision_accuracy"], row["seconds"])
        if best is None or m["decision_accuracy"] >= best[0]:
            best = (m["decision_accuracy"], epoch + 1, {k: v.detach().clone() for k, v in net.state_dict().items()}, m)
        if stopped:
            log.warning("stopped after %.2f h (--max-hours %s) in epoch %d", (time.perf_counter() - t0) / 3600,
                        max_hours, epoch + 1)
            break
    train_s = time.perf_counter() - t0
    net.load_state_dict(best[2])
    net.eval()
    meta = {"train": _provenance(tr), "val": _provenance(va), "holdout": holdout, "epochs": epochs,
            "epochs_run": len(history), "stopped_early": stopped, "best_epoch": best[1], "batch": batch, "lr": lr,
            "seed": seed, "threads": threads, "train_seconds": round(train_s, 1), "val_metrics": best[3],
            "history": history, "torch": torch.__version__, "cpu": platform.processor() or platform.machine(),
            "parameters": int(sum(p.numel() for p in net.parameters())), "command": command}
    meta["agent"] = agent_check(net, va)
    log.info("whole agent on %d held-out decisions: %.1f %% parsed, action %.1f %%, decision %.1f %%; %.1f ms per "
             "decision (median, 1 thread; p90 %.1f, first of an episode %.1f)", meta["agent"]["n"],
             100 * meta["agent"]["parse_ok"], 100 * meta["agent"]["action_accuracy"],
             100 * meta["agent"]["decision_accuracy"], meta["agent"]["ms_median"], meta["agent"]["ms_p90"],
             meta["agent"]["ms_first_of_episode"])
    save_weights(Path(out), net, ARCH, meta)
    # A weights file inside the repository gets its sha256 recorded (models/weights.sha256),
    # or the loader would refuse the retrained shipped file; one outside is not checked.
    if (name := record_sha256(Path(out))) is not None:
        log.info("recorded the sha256 of %s in %s", name, SHA256_TABLE.relative_to(REPO))
    meta["file_bytes"] = Path(out).stat().st_size
    if card is not None:
        write_card(Path(card), Path(out), meta)
    return meta


def _f(v, digits=3):
    return "n/a" if v is None else f"{v:.{digits}f}"


def _provenance(d: dict) -> dict:
    seeds = sorted(int(e["seed"]) for e in d["episodes"])
    acts = [s["action"] for s in d["samples"]]
    return {"dirs": d["dirs"], "manifests": d["manifests"], "episodes": len(seeds), "decisions": len(acts),
            "seed_range": [seeds[0], seeds[-1]] if seeds else None,
            "actions": {a: acts.count(a) for a in ACTIONS}}


def write_card(path: Path, weights: Path, meta: dict) -> None:
    """The model card (Markdown), written atomically."""
    v, a = meta["val_metrics"], meta["agent"]

    def pct(x):
        return "n/a" if x is None else f"{100 * x:.1f} %"

    def split_row(name, p):
        return (f"| {name} | {', '.join(f'`{d}`' for d in p['dirs'])} "
                f"| seeds {p['seed_range'][0]} .. {p['seed_range'][1]} "
                f"| {p['episodes']} | {p['decisions']} | {', '.join(f'{a} {n}' for a, n in p['actions'].items())} |")

    per_action = "\n".join(f"| {a} | {m['n']} | {pct(m['accuracy'])} | {_f(m.get('box_iou'))} |"
                           for a, m in v["per_action"].items())
    hist = "\n".join(f"| {h['epoch']} | {h['train_loss']['total']:.3f} "
                     f"| {h['val_loss'].get('total', float('nan')):.3f} "
                     f"| {pct(h['val_action'])} | {pct(h['val_frame'])} | {_f(h['val_iou'])} | "
                     f"{_f(h['val_centre_error'], 0)} | {pct(h['val_decision'])} |" for h in meta["history"])
    holdout = (f"the last {meta['holdout']:.0%} of the training directories' episodes by seed" if meta["holdout"]
               else "separate directories")
    gen = json.dumps([m["generator"] for m in meta["train"]["manifests"]])[:600]
    reproduce = (f"\nReproduce (same data, same seed: identical weights on this torch build): `{meta['command']}`"
                 if meta.get("command") else "")
    text = f"""# Model card: owmm_embedded (the Fetch's embedded OWMM agent)

**File**: `{weights.name}` ({meta['file_bytes'] / 1e6:.2f} MB, safetensors, {meta['parameters']:,} parameters;
architecture and this provenance in the file's metadata). Loaded by `vlm/fetch/embedded_agent.py`
(`EmbeddedAgent`, agent spec `embedded[:WEIGHTS]`).

**What it does**: one OWMM-Agent decision from what OWMM-Agent sees: the 8 scene frames, the head view
(both at 160 x 120), the instruction and the history. One CNN shared over the nine images; the
instruction, the history line, the object and the current target receptacle (parsed from the
instruction) embedded with the frozen all-MiniLM-L6-v2; heads for the action (4-way), the scene
frame (a pointer over the 8 frames) and the box (a 20 x 15 grid of cells on the reference image:
the retrieved frame for a nav_to_point after search_scene_frame, else the head view). The reply's
`reasoning` and `summarization` are template sentences (the expert's), not generated text.

**Training data** (`app.py dataset fetch`; generator: `{gen}`):

| split | directories | seeds | episodes | decisions | actions |
| --- | --- | --- | --- | --- | --- |
{split_row('train', meta['train'])}
{split_row('held out', meta['val'])}

Held-out split: {holdout}.

**Training**: {meta['epochs_run']} of {meta['epochs']} epochs\
{' (stopped by --max-hours)' if meta['stopped_early'] else ''},
batch {meta['batch']}, Adam, one-cycle LR max {meta['lr']}, seed {meta['seed']}, deterministic torch algorithms,
{meta['threads']} CPU threads ({meta['cpu']}, torch {meta['torch']}); {meta['train_seconds'] / 60:.1f} min.
Best epoch by held-out decision accuracy: {meta['best_epoch']}.{reproduce}

| epoch | train loss | val loss | action | frame | box IoU | centre error | decision |
| --- | --- | --- | --- | --- | --- | --- | --- |
{hist}

**Held-out numbers** (best epoch; {v['n']} decisions):

| measure | value |
| --- | --- |
| action accuracy | {pct(v['action_accuracy'])} |
| frame accuracy (search_scene_frame, {v['n_frame']}) | {pct(v['frame_accuracy'])} |
| box IoU, mean ({v['n_box']} boxes; gold action and reference) | {_f(v['box_iou'])} |
| boxes with IoU >= 0.5 | {pct(v['box_iou50'])} |
| box centre error, median (0..1000 units) | {_f(v['box_centre_error'], 1)} |
| decision accuracy (action right and frame right / IoU >= 0.5) | {pct(v['decision_accuracy'])} |
| reference parsed from the history = the gold one (nav_to_point) | {pct(v['reference_parse_agreement'])} |

**The whole agent** (`EmbeddedAgent.decide` on {a['n']} held-out decisions of {a['episodes']} episodes, images
upsampled to 640 x 480, the box reference parsed from the history, 1 torch thread): {pct(a['parse_ok'])} of the
replies pass the strict parser; action right {pct(a['action_accuracy'])}; decision right {pct(a['decision_accuracy'])};
**{a['ms_median']:.1f} ms per decision** (median; p90 {a['ms_p90']:.1f}, max {a['ms_max']:.1f}; the first decision of an
episode, which encodes its scene frames: {a['ms_first_of_episode']:.1f} ms), measured while training on this machine.

| gold action | n | action accuracy | box IoU (mean) |
| --- | --- | --- | --- |
{per_action}

**What it does not do**: it is not a general VLM: it knows only this repository's rendered homes,
furniture and objects, and instructions in the generator's phrasings (the object and the receptacles
are parsed from them; other phrasings fall back to generic words and the whole-sentence embedding).
It does not use the head camera's depth, does not reason over more than the last outcome line and
the parsed state (holding, reference frame, last action and whether it failed), and writes template
sentences, not free text. The held-out split comes from the same generator as the training data, so
these numbers say nothing about other homes, renderers or real images; closed-loop success must be
measured with `app.py eval` on unseen seeds. benchmarks/README.md quotes the test splits
(`benchmarks/owmm_steps.py`: test and test_unseen homes, and suites that remove or swap what the agent
reads; `benchmarks/owmm_episodes.py`: closed loop).
"""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
