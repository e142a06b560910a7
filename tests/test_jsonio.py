"""common/jsonio.py's writers are atomic: a reader sees the old file or the whole new one,
and a failure leaves the old file and no temporary file behind."""
import json

import numpy as np
import pytest

from common.jsonio import atomic_open, write_json, write_text_atomic


def _leftovers(directory):
    return sorted(p.name for p in directory.iterdir() if p.name.endswith(".tmp"))


def test_write_json_whose_object_cannot_be_serialized_leaves_the_old_file_and_no_temp_file(tmp_path):
    path = write_json(tmp_path / "report.json", {"a": 1})
    before = path.read_bytes()
    with pytest.raises(TypeError):
        write_json(path, {"a": 2, "bad": object()})
    assert path.read_bytes() == before
    assert _leftovers(tmp_path) == []


def test_atomic_open_that_fails_while_writing_leaves_the_old_file_and_no_temp_file(tmp_path):
    path = write_text_atomic(tmp_path / "table.md", "old\n")
    with pytest.raises(RuntimeError):
        with atomic_open(path) as fh:
            fh.write("half of the new")
            raise RuntimeError("disk full")
    assert path.read_text() == "old\n"
    assert _leftovers(tmp_path) == []


def test_atomic_open_that_fails_on_a_new_file_creates_nothing(tmp_path):
    with pytest.raises(RuntimeError):
        with atomic_open(tmp_path / "new.npz", "wb"):
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_write_json_keeps_the_formatting_it_is_asked_for(tmp_path):
    obj = {"b": [1, 2.5], "a": {"x": "é"}}
    assert write_json(tmp_path / "d.json", obj).read_text() == json.dumps(obj, indent=2) + "\n"
    assert write_json(tmp_path / "i.json", obj, indent=1).read_text() == json.dumps(obj, indent=1) + "\n"
    assert (write_json(tmp_path / "n.json", obj, indent=1, newline=False).read_text()
            == json.dumps(obj, indent=1))
    assert write_json(tmp_path / "c.json", obj, indent=None).read_text() == json.dumps(obj) + "\n"


def test_write_json_replaces_the_file_and_creates_its_directory(tmp_path):
    path = tmp_path / "a" / "b" / "out.json"
    write_json(path, {"v": 1})
    write_json(path, {"v": np.int64(2)})
    assert json.loads(path.read_text()) == {"v": 2}
    assert _leftovers(path.parent) == []


def test_atomic_open_binary_writes_what_numpy_reads_back(tmp_path):
    path = tmp_path / "shard.npz"
    with atomic_open(path, "wb") as fh:
        np.savez_compressed(fh, x=np.arange(5))
    with np.load(path) as z:
        assert z["x"].tolist() == [0, 1, 2, 3, 4]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["shard.npz"]
