"""The project's one JSON writer: every JSON file (and JSON line on stdout) it writes is
valid JSON (RFC 8259), which has no NaN or Infinity.

`to_jsonable(obj)` converts numpy scalars and arrays, tuples, sets and Paths to plain JSON
values and replaces every non-finite float (NaN, +inf, -inf) with None; `dumps(obj)` then
serializes with `allow_nan=False`. When a top-level dict held non-finite values, the output
says so in a top-level `"non_finite"` list naming each field by its path, e.g.
`["tracking.right.max_error", "rows[3].force"]` (merged with a list already there). Other
top-level values (lists) cannot carry the note; the paths are logged as a warning instead.

- `dumps(obj, *, indent=None, default=None) -> str`
- `write_json(path, obj, *, indent=2, default=None, newline=True)`: atomic; the file ends
  in a newline unless `newline=False`.
- `append_jsonl(fh, obj, *, default=None)`: one line to an open text file.

Every file is written atomically (`atomic_open`): into a temporary file beside it, flushed
to disk, then renamed over it, so a reader (or a concurrent writer) sees the old file or
the whole new one, never half of one; a failure leaves the old file and no temporary file.
`write_text_atomic` does the same for other text.
"""
from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import threading
from collections.abc import Callable, Iterator
from pathlib import Path, PurePath
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

NOTE_KEY = "non_finite"


def _join(path: str, key) -> str:
    return f"{path}.{key}" if path else str(key)


def _key(k):
    if isinstance(k, np.generic):
        k = k.item()
    if isinstance(k, float) and not math.isfinite(k):
        return str(k)  # json.dumps would write "NaN" as the key; say it plainly
    if k is None or isinstance(k, (str, int, float, bool)):
        return k
    return str(k)


def _convert(obj, path: str, found: list[str], default: Callable[[Any], Any] | None):
    if obj is None or isinstance(obj, (str, bool)):
        return obj
    if isinstance(obj, np.ndarray):
        obj = obj.tolist()
    elif isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        if math.isfinite(obj):
            return float(obj)
        found.append(path or "<value>")
        return None
    if isinstance(obj, complex):
        return _convert(str(obj), path, found, default)
    if isinstance(obj, dict):
        return {_key(k): _convert(v, _join(path, _key(k)), found, default) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_convert(v, f"{path}[{i}]", found, default) for i, v in enumerate(obj)]
    if isinstance(obj, (set, frozenset)):
        items = sorted(obj, key=repr)
        return [_convert(v, f"{path}[{i}]", found, default) for i, v in enumerate(items)]
    if isinstance(obj, PurePath):
        return str(obj)
    if default is not None:
        return _convert(default(obj), path, found, default)
    raise TypeError(f"{path or 'value'}: {type(obj).__name__} is not JSON serializable")


def to_jsonable(obj, *, default: Callable[[Any], Any] | None = None) -> tuple[Any, list[str]]:
    """(plain JSON value, paths of the non-finite floats that became None)."""
    found: list[str] = []
    return _convert(obj, "", found, default), found


def annotated(obj, *, default: Callable[[Any], Any] | None = None):
    """The plain JSON value with the `non_finite` note added (top-level dicts)."""
    value, found = to_jsonable(obj, default=default)
    if found:
        if isinstance(value, dict):
            earlier = value.get(NOTE_KEY)
            earlier = list(earlier) if isinstance(earlier, list) else []
            value[NOTE_KEY] = earlier + [p for p in found if p not in earlier]
        else:
            log.warning("non-finite values written as null: %s", ", ".join(found))
    return value


def dumps(obj, *, indent: int | None = None, default: Callable[[Any], Any] | None = None) -> str:
    """Valid JSON text of `obj` (non-finite floats as null, listed under `non_finite`)."""
    return json.dumps(annotated(obj, default=default), indent=indent, allow_nan=False)


@contextlib.contextmanager
def atomic_open(path, mode: str = "w", *, encoding: str | None = "utf-8") -> Iterator[Any]:
    """An open file whose content replaces `path` only when the block ends without an error
    (temporary file beside `path`, fsync, os.replace); on an error the temporary file is
    removed and `path` is untouched. Creates the parent directory. `mode` "w" (text, in
    `encoding`) or "wb"."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # Unique per process and thread: concurrent writers never share a temporary file.
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        with open(tmp, mode, encoding=encoding if mode == "w" else None) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path, text: str, *, encoding: str = "utf-8") -> Path:
    """Writes `text` to `path` atomically (see `atomic_open`)."""
    path = Path(path)
    with atomic_open(path, "w", encoding=encoding) as fh:
        fh.write(text)
    return path


def write_json(path, obj, *, indent: int | None = 2, default: Callable[[Any], Any] | None = None,
               newline: bool = True) -> Path:
    """Writes `obj` to `path` atomically as valid JSON, plus a newline unless `newline` is
    False; creates the parent directory. `obj` is serialized before anything is written, so
    an object that cannot be serialized leaves the old file as it was."""
    text = dumps(obj, indent=indent, default=default) + ("\n" if newline else "")
    return write_text_atomic(path, text)


def append_jsonl(fh, obj, *, default: Callable[[Any], Any] | None = None) -> None:
    """Writes `obj` as one JSON line to the open text file `fh`."""
    fh.write(dumps(obj, default=default) + "\n")
