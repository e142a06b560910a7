"""The Fetch agent dataset's on-disk format (vlm/fetch/dataset.py): what is written is read
back, the per-sample frame order is applied, an incomplete directory is refused."""
from __future__ import annotations

import json

import numpy as np
import pytest

from common.errors import UserError
from vlm.fetch.dataset import (
    DatasetWriter,
    agent_depth,
    agent_image,
    iter_shards,
    read_manifest,
)


def _frames():
    return [np.full((48, 64, 3), 10 * k, np.uint8) for k in range(8)]


def test_written_samples_read_back_with_their_frame_order(tmp_path):
    w = DatasetWriter(tmp_path, split="train", image_size=(16, 12), episodes_per_shard=2)
    perm = [7, 6, 5, 4, 3, 2, 1, 0]
    for seed in (1, 2, 3):
        ego = np.full((48, 64, 3), seed, np.uint8)
        meta = {"step": 1, "action": "search_scene_frame", "frame": 3, "box": None, "box_image": -1}
        w.add_episode(seed=seed, instruction=f"task {seed}", frames=_frames(),
                      decisions=[(ego, np.full((48, 64), 2.0), perm, meta)])
    manifest = w.close(generator={"name": "test"})
    assert manifest["episodes"] == 3 and manifest["decisions"] == 3 and len(manifest["shards"]) == 2
    assert read_manifest(tmp_path)["image_size"] == [16, 12]
    shards = list(iter_shards(tmp_path))
    assert [len(s) for s in shards] == [2, 1]
    images = shards[1].images(0)
    assert images.shape == (9, 12, 16, 3)
    assert [int(im[0, 0, 0]) for im in images[:8]] == [70, 60, 50, 40, 30, 20, 10, 0]
    assert int(images[8][0, 0, 0]) == 3 and shards[1].samples[0]["seed"] == 3
    assert shards[0].ego_depth.dtype == np.float16 and float(shards[0].ego_depth[0, 0, 0]) == 2.0


def test_a_dataset_without_its_manifest_is_refused(tmp_path):
    w = DatasetWriter(tmp_path, split="train", episodes_per_shard=1)
    w.add_episode(seed=1, instruction="x", frames=_frames(), decisions=[])
    with pytest.raises(UserError, match="no manifest.json"):
        read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(UserError, match="format"):
        read_manifest(tmp_path)


def test_a_perm_that_is_not_a_permutation_is_an_error(tmp_path):
    w = DatasetWriter(tmp_path, split="train")
    with pytest.raises(ValueError, match="permutation"):
        w.add_episode(seed=1, instruction="x", frames=_frames(),
                      decisions=[(np.zeros((8, 8, 3), np.uint8), np.ones((8, 8)), [0] * 8, {})])


def test_agent_image_averages_and_agent_depth_keeps_edges():
    a = np.zeros((4, 4, 3), np.uint8)
    a[:, :2] = 200
    assert agent_image(a, (2, 2))[:, :, 0].tolist() == [[200, 0], [200, 0]]
    d = np.array([[1.0, np.inf], [1.0, np.inf]], np.float32)
    assert agent_depth(d, (2, 2)).tolist() == [[1.0, np.inf], [1.0, np.inf]]
    assert agent_depth(np.ones((8, 8)), (4, 2)).shape == (2, 4)
