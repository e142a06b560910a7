"""Checks at the boundary, shared by every loader (scenarios, station config, databases,
weights, images): read a text file as UTF-8, load YAML without guessing, check types
without coercion, finiteness, ranges and vector lengths. Every failure is one
`UserError` line "FILE: FIELD: what is wrong".

No coercion: a number field takes an int or a float (never a bool, never a string such
as "4" or "nan"); an int field takes an int (not 1.0, not True); a string field a string;
a bool field true or false; a list a list (a string "444" is not a list of three 4s).

YAML is read with PyYAML's safe loader plus two things: YAML 1.2's plain float syntax
(`1e-3`, `2e6`, which YAML 1.1 reads as strings; Drake's own reader takes them as
numbers), and Drake's variant tags (`!FovDegrees {y: 50}` becomes a mapping with a
`_tag` key, as pydrake.common.yaml.yaml_load does).

`load_typed(path, schema)` is the one reader of typed YAML config files (the G1 station
config, G1 and Fetch scenarios): read, parse, `check_types`, then pydrake's
yaml_load_typed, whose conversion errors are turned into a line naming the field.
"""
from __future__ import annotations

import dataclasses
import json
import math
import re
import typing
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import yaml

from common.errors import UserError
from common.paths import REPO

# ---------------------------------------------------------------------------- messages


def shown(path: Path | str) -> str:
    """`path` relative to the repository when it is inside it, else as given."""
    path = Path(path)
    try:
        return str(path.resolve().relative_to(REPO))
    except (ValueError, OSError):
        return str(path)


def one_line(text: Any) -> str:
    return " ".join(str(text).split())


def error(file: Any, field: str, what: str) -> UserError:
    """The one-line error "FILE: FIELD: what is wrong" (no FIELD: "FILE: what")."""
    head = f"{file}: {field}: " if field else f"{file}: "
    return UserError(one_line(head + what))


def _brief(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


# ---------------------------------------------------------------------------- files


def read_bytes(path: Path | str, *, file: str | None = None) -> bytes:
    path = Path(path)
    file = file or shown(path)
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise error(file, "", "file not found") from None
    except IsADirectoryError:
        raise error(file, "", "is a directory, not a file") from None
    except OSError as e:
        raise error(file, "", f"cannot read ({e.strerror or type(e).__name__})") from None


def decode_utf8(raw: bytes, *, file: str) -> str:
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise error(file, "", f"not UTF-8 text (byte {e.start}: {raw[e.start:e.start + 1]!r})") from None


def read_text(path: Path | str, *, file: str | None = None) -> str:
    """The file's text, strictly UTF-8; a missing, unreadable or non-UTF-8 file is one line."""
    file = file or shown(path)
    return decode_utf8(read_bytes(path, file=file), file=file)


class _Loader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    """SafeLoader (libyaml's when installed: the same data, faster) + YAML 1.2 plain
    floats (1e-3) + Drake's variant tags as `_tag`."""


# YAML 1.2 core schema floats that YAML 1.1 leaves as strings: an exponent without a dot
# or without a sign (1e6, 1e-3, 1.5e3). Quoted scalars are never resolved, so "1e6" stays
# a string.
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def _variant(loader, tag, node):
    if not isinstance(node, yaml.MappingNode):
        raise yaml.constructor.ConstructorError(
            None, None, f"the tag {tag} must be on a mapping", node.start_mark)
    result = loader.construct_mapping(node, deep=True)
    result["_tag"] = tag
    return result


_Loader.add_multi_constructor("", _variant)


def load_yaml(text: str, *, file: str) -> Any:
    """Parses YAML text (see the module docstring); a syntax error is one line with the
    line and column."""
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as e:
        raise error(file, "", f"malformed YAML: {one_line(e)}") from None
    except (ValueError, TypeError, OverflowError) as e:  # e.g. a float too large
        raise error(file, "", f"malformed YAML: {one_line(e)}") from None


def load_json(text: str, *, file: str) -> Any:
    """Parses JSON text; a syntax error is one line "FILE:LINE:COL: malformed JSON: why"."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise UserError(f"{file}:{e.lineno}:{e.colno}: malformed JSON: {e.msg}") from None
    except (ValueError, RecursionError) as e:  # e.g. an integer of more than 4300 digits
        raise error(file, "", f"malformed JSON: {one_line(e)[:200]}") from None


def read_yaml(path: Path | str, *, file: str | None = None) -> Any:
    file = file or shown(path)
    return load_yaml(read_text(path, file=file), file=file)


# ---------------------------------------------------------------------------- types


def is_number(x: Any) -> bool:
    """int or float, not bool."""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _type_name(kind) -> str:
    return {float: "a number", int: "an integer", str: "a string", bool: "true or false"}.get(
        kind, getattr(kind, "__name__", str(kind)))


def schema_fields(schema) -> dict | None:
    """name -> type of a dataclass or a pydrake config struct (its __fields__)."""
    if dataclasses.is_dataclass(schema) and isinstance(schema, type):
        return typing.get_type_hints(schema)
    if isinstance(schema, type) and hasattr(schema, "__fields__"):
        try:
            return {f.name: f.type for f in schema.__fields__}
        except (TypeError, AttributeError):
            return None
    return None


def check_types(schema, raw: Any, *, file: str, field: str = "", unknown: bool = True) -> None:
    """Checks raw YAML/JSON data against `schema` (a dataclass, a pydrake config struct,
    float, int, str, bool, list[T], dict[str, T], Optional[T]) without coercion; raises one
    line naming the first bad field. Keys not in a dataclass are errors when `unknown`.
    Types it does not know (Drake variants, transforms) are left to the typed loader."""
    origin = typing.get_origin(schema)
    args = typing.get_args(schema)
    if schema is float:
        if not is_number(raw):
            raise error(file, field, f"must be a number, got {_brief(raw)}")
        return
    if schema is int:
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise error(file, field, f"must be an integer, got {_brief(raw)}")
        return
    if schema is str:
        if not isinstance(raw, str):
            raise error(file, field, f"must be a string, got {_brief(raw)}")
        return
    if schema is bool:
        if not isinstance(raw, bool):
            raise error(file, field, f"must be true or false, got {_brief(raw)}")
        return
    if origin is list:
        if not isinstance(raw, list):
            raise error(file, field, f"must be a list, got {_brief(raw)}")
        (elem,) = args
        for i, item in enumerate(raw):
            check_types(elem, item, file=file, field=f"{field}[{i}]", unknown=unknown)
        return
    if origin is dict:
        if not isinstance(raw, dict):
            raise error(file, field, f"must be a mapping, got {_brief(raw)}")
        key_type, value_type = args
        for key, value in raw.items():
            check_types(key_type, key, file=file, field=f"{field} key {_brief(key)}", unknown=unknown)
            check_types(value_type, value, file=file, field=f"{field}.{key}" if field else str(key),
                        unknown=unknown)
        return
    if origin is typing.Union:
        if raw is None and type(None) in args:
            return
        simple = [a for a in args if a is not type(None)]
        if len(simple) == 1:
            check_types(simple[0], raw, file=file, field=field, unknown=unknown)
        return  # a real variant: the typed loader checks it
    fields = schema_fields(schema)
    if fields is None:
        return
    if not isinstance(raw, dict):
        raise error(file, field or "top level", f"must be a mapping, got {_brief(raw)}")
    for key, value in raw.items():
        name = f"{field}.{key}" if field else str(key)
        if key == "_tag":  # a variant's tag (`!FovDegrees`), as pydrake's yaml_load reports it
            if not (isinstance(value, str) and value.startswith("!")):
                raise error(file, name, f"must be a YAML tag such as !Name, got {_brief(value)}")
            continue
        if key not in fields:
            if unknown:
                raise error(file, name, f"unknown field (known: {', '.join(fields)})")
            continue
        check_types(fields[key], value, file=file, field=name, unknown=unknown)


# ---------------------------------------------------------------------------- values


def _interval(lo, hi, lo_open, hi_open) -> str:
    left = "(" if lo_open or lo is None else "["
    right = ")" if hi_open or hi is None else "]"
    return f"{left}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}{right}"


def number(x: Any, *, file: str, field: str, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False, hi_open: bool = False, unit: str = "") -> float:
    """`x` as a finite float inside the interval (None: unbounded); else one line."""
    if not is_number(x):
        raise error(file, field, f"must be a number, got {_brief(x)}")
    try:
        v = float(x)
    except OverflowError:
        raise error(file, field, f"must be a finite number, got an integer of {len(str(x))} digits") from None
    if not math.isfinite(v):
        raise error(file, field, f"must be a finite number, got {v!r}")
    if ((lo is not None and (v < lo or (lo_open and v == lo)))
            or (hi is not None and (v > hi or (hi_open and v == hi)))):
        u = f" {unit}" if unit else ""
        raise error(file, field, f"{v!r} outside {_interval(lo, hi, lo_open, hi_open)}{u}")
    return v


def optional_number(x: Any, **kwargs) -> float:
    """NaN means "not given" (kept as NaN); anything else as `number`."""
    if is_number(x) and isinstance(x, float) and math.isnan(x):
        return x
    return number(x, **kwargs)


def integer(x: Any, *, file: str, field: str, lo: int | None = None, hi: int | None = None) -> int:
    if isinstance(x, bool) or not isinstance(x, int):
        raise error(file, field, f"must be an integer, got {_brief(x)}")
    if (lo is not None and x < lo) or (hi is not None and x > hi):
        raise error(file, field, f"{x} outside {_interval(lo, hi, False, False)}")
    return x


def vector(x: Any, n: int | None, *, file: str, field: str, **bounds) -> tuple[float, ...]:
    """A list of `n` finite numbers (n None: any length), each inside the bounds."""
    if isinstance(x, (str, bytes, dict)) or not isinstance(x, (list, tuple)):
        what = f"a list of {n} numbers" if n is not None else "a list of numbers"
        raise error(file, field, f"must be {what}, got {_brief(x)}")
    if n is not None and len(x) != n:
        raise error(file, field, f"must have {n} entries, got {len(x)}")
    return tuple(number(v, file=file, field=f"{field}[{i}]", **bounds) for i, v in enumerate(x))


def string(x: Any, *, file: str, field: str, choices: Iterable[str] | None = None,
           nonempty: bool = False) -> str:
    if not isinstance(x, str):
        raise error(file, field, f"must be a string, got {_brief(x)}")
    if nonempty and not x.strip():
        raise error(file, field, "must be a non-empty string")
    if choices is not None and x not in tuple(choices):
        raise error(file, field, f"{x!r} is not one of {', '.join(map(repr, choices))}")
    return x


def boolean(x: Any, *, file: str, field: str) -> bool:
    if not isinstance(x, bool):
        raise error(file, field, f"must be true or false, got {_brief(x)}")
    return x


# ---------------------------------------------------------------------------- typed files


def load_typed(path: Path | str, schema, *, file: str | None = None, require_all: bool = False,
               overrides: dict | None = None):
    """The YAML file `path` as an instance of `schema` (a dataclass whose field types
    pydrake's yaml_load_typed reads), or one UserError line "FILE: FIELD: what is wrong".

    The file is read as UTF-8 and parsed (`read_yaml`); root keys starting with "_" are
    templates (anchors) and are dropped, as pydrake's yaml_load does. Then `check_types`
    (no coercion, no unknown fields), then yaml_load_typed; a conversion error is turned
    into a line naming the field (`_first_bad_field`). With `require_all`, every field of
    the schema's dataclasses must be given (the top level must then be a mapping); Drake's
    own config structs keep Drake's defaults for what is not given. `overrides` {field:
    value} then replace top-level fields (each value converted to the field's type)."""
    from pydrake.common.yaml import yaml_load_typed

    path = Path(path)
    file = file or shown(path)
    raw = read_yaml(path, file=file)
    if isinstance(raw, dict):
        raw = {k: v for k, v in raw.items() if not (isinstance(k, str) and k.startswith("_"))}
    if require_all and not isinstance(raw, dict):
        raise UserError(f"{file}: top level: expected a mapping, got {raw!r}")
    if raw is not None:
        check_types(schema, raw, file=file)
    if require_all:  # a missing field is no conversion error: look for it before loading
        bad = _first_bad_field(schema, raw, "", path=path, require_all=True)
        if bad is not None:
            raise UserError(f"{file}: {bad}")
    try:
        value = yaml_load_typed(schema=schema, filename=str(path))
    except Exception as e:  # noqa: BLE001 - any conversion error is the file's
        bad = _first_bad_field(schema, raw, "", path=path, require_all=require_all)
        raise UserError(f"{file}: {bad or one_line(e) or type(e).__name__}") from None
    for key, new in (overrides or {}).items():
        if not hasattr(value, key):
            raise UserError(f"{file}: unknown field {key!r}")
        setattr(value, key, type(getattr(value, key))(new))
    return value


def _first_bad_field(schema, raw, where: str, *, path: Path, require_all: bool) -> str | None:
    """The first field of `raw` that yaml_load_typed rejects for `schema`, as
    "field.path: reason" (Drake's conversion errors name only the leaf, if anything),
    descending into dataclasses and lists of them; with `require_all` also the first field
    of a dataclass that is not given ("field.path: missing"). A Drake config struct at the
    top level is checked whole by Drake's loader, then field by field."""
    from pydrake.common.yaml import yaml_load_typed

    fields = schema_fields(schema)
    if fields is None:
        return None
    if not isinstance(raw, dict):
        return f"{where or 'top level'}: expected a mapping, got {raw!r}"
    for key, value in raw.items():
        name = f"{where}.{key}" if where else str(key)
        if key not in fields:
            return f"{name}: unknown field (known: {', '.join(fields)})"
        kind = fields[key]
        try:
            if dataclasses.is_dataclass(kind):
                inner = _first_bad_field(kind, value, name, path=path, require_all=require_all)
                if inner:
                    return inner
            elif schema_fields(kind) is not None and not where:  # a Drake config struct
                inner = _first_bad_drake_field(kind, value, name, path=path, key=key)
                if inner:
                    return inner
                continue
            elif typing.get_origin(kind) is list and isinstance(value, list):
                (elem,) = typing.get_args(kind)
                if not dataclasses.is_dataclass(elem):
                    inner = _first_bad_item(schema, key, value, name)
                    if inner:
                        return inner
                for i, item in enumerate(value if dataclasses.is_dataclass(elem) else ()):
                    inner = _first_bad_field(elem, item, f"{name}[{i}]", path=path, require_all=require_all)
                    if inner:
                        return inner
            yaml_load_typed(schema=schema, data=yaml.safe_dump({key: value}))
        except Exception as e:  # noqa: BLE001 - any conversion error is the file's
            return f"{name}: {one_line(e)}"
    if require_all and dataclasses.is_dataclass(schema):
        missing = [f.name for f in dataclasses.fields(schema) if f.name not in raw]
        if missing:
            return f"{where + '.' if where else ''}{missing[0]}: missing"
    return None


def _first_bad_item(schema, key: str, value: list, name: str) -> str | None:
    """The first item of the list field `key` that yaml_load_typed rejects, as
    "name[i]: bad value ..." (None when the whole list loads)."""
    from pydrake.common.yaml import yaml_load_typed

    try:
        yaml_load_typed(schema=schema, data=yaml.safe_dump({key: value}))
        return None
    except Exception:  # noqa: BLE001 - any conversion error is the file's
        pass
    for i, item in enumerate(value):
        try:
            yaml_load_typed(schema=schema, data=yaml.safe_dump({key: [item]}))
        except Exception:  # noqa: BLE001 - any conversion error is the file's
            return f"{name}[{i}]: bad value {item!r}"
    return None


def _first_bad_drake_field(schema, raw, name: str, *, path: Path, key: str) -> str | None:
    """Checks a Drake config struct (the top-level field `key` of the file) with Drake's
    own loader; on an error, finds the sub-field (Drake's messages do not always name it)."""
    from pydrake.common.yaml import yaml_load_typed

    try:
        yaml_load_typed(schema=schema, filename=str(path), child_name=key)
        return None
    except Exception as e:  # noqa: BLE001 - any conversion error is the file's
        whole = one_line(e)
    if isinstance(raw, dict):
        for sub, value in raw.items():
            if isinstance(value, dict) and "_tag" in value:
                continue  # a tagged variant (e.g. !FocalLength) does not round-trip through safe_dump
            try:
                yaml_load_typed(schema=schema, data=yaml.safe_dump({sub: value}))
            except Exception as e:  # noqa: BLE001 - any conversion error is the file's
                return f"{name}.{sub}: {one_line(e)}"
    return f"{name}: {whole}"


# The last file each schema loaded through `load_station_typed`: schema -> ((path, size, mtime_ns), config).
_STATION_CACHE: dict = {}


def load_station_typed(path: Path | str, schema, check_values):
    """A station configuration file (every field given: `load_typed(require_all=True)`, then
    `check_values(cfg, file=...)`), loaded once per file version (path, size, mtime); each
    call returns its own copy."""
    import copy

    path = Path(path)
    where = shown(path)
    try:
        stat = path.stat()
        key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
    except OSError:
        key = None
    cached = _STATION_CACHE.get(schema)
    if key is not None and cached is not None and cached[0] == key:
        return copy.deepcopy(cached[1])
    cfg = load_typed(path, schema, file=where, require_all=True)
    check_values(cfg, file=where)
    if key is not None:
        _STATION_CACHE[schema] = (key, cfg)
        return copy.deepcopy(cfg)
    return cfg
