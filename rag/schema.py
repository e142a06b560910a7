"""The two parameter databases (databases/impedance.json, databases/gripper.json): typed
entries, validated at load against the safety envelope of common/envelope.py.

Every problem a user can cause ends in one `UserError` line that names the file and, where
there is one, the entry and the field: malformed JSON (file, line, column), a file that is
not UTF-8, a missing or unknown field, a value of the wrong JSON type (no coercion: a gain
vector is a list of three numbers, never a string "444"; true is not a number), a
duplicate id, a gain that is NaN, negative, below the database floor (K_MIN, D_MIN) or above
the envelope, an angle outside the finger joint's limits, an empty database, an alias or
near-miss phrasing that is not one line of text, too long, of an unknown style, or shared
with another entry.

Phrasings: an entry may carry `aliases`, other phrasings of the task grouped by
style (ALIAS_STYLES), each indexed as its own vector, and (impedance entries) `near_misses`,
requests that look like the task but are not it, indexed as rivals (rag/retrieval.py).

This module imports neither torch nor FAISS, so validating a database is cheap.
"""
from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

from common.envelope import D_MAX, K_MAX, check_gain_vector, check_gripper_angle
from common.errors import UserError
from common.paths import REPO
from common.types import ARMS
from common.validation import decode_utf8, error, is_number, load_json, read_bytes

REPO_ROOT = REPO
DATABASE_DIR = REPO_ROOT / "databases"
IMPEDANCE_PATH = DATABASE_DIR / "impedance.json"
GRIPPER_PATH = DATABASE_DIR / "gripper.json"

IMPEDANCE_SCHEMA = "impedance/1"
GRIPPER_SCHEMA = "gripper/1"
# Material classes of gripper entries ("none" = nothing held).
MATERIALS = ("none", "rigid", "soft", "deformable", "fragile")
# Ids are what scenes, `app.py render` ground truth and tests refer to.
ID_PATTERN = re.compile(r"^[a-z][a-z0-9_]*$")

# The smallest gain a database may hold, paper scale (the envelope's lower end is 0,
# exclusive): a gain below it is a typo, not a task (K = 1e-300 would otherwise pass and,
# as the most compliant entry, become the fallback). The softest shipped gains are K = 2,
# D = 1; K = 0.1 is 10 N/m, D = 0.1 is 2 N s/m in SI (systems/g1/impedance.py).
K_MIN = 0.1
D_MIN = 0.1

# The styles an entry's `aliases` are written in (databases/README.md). The phrasings that
# calibrate the abstention and the ones that test retrieval use other styles
# (rag/abstention.py: CALIBRATION_STYLES, TEST_STYLES); tests check the three sets are disjoint.
ALIAS_STYLES = {
    "paper": "the label as the VLM emits it (the question tree's leaf), or the task's row name in the "
             "paper's impedance table ('Grasp from table (R)')",
    "terse": "an imperative of 2 to 5 words ('wipe spill', 'grab the teddy')",
    "synonym": "another name of the task's object or surface, as a short noun phrase, optionally with a verb "
               "('tissue-paper cup', 'teddy bear', 'cherry tomato')",
}
# Longest alias or near-miss phrasing, in characters (a phrasing, not a paragraph), and the
# most phrasings one field of one entry may hold.
MAX_PHRASE_CHARS = 200
MAX_PHRASES = 64

_TOP_KEYS = {"schema": True, "units": False, "entries": True}
_IMPEDANCE_KEYS = {"id": True, "label": True, "description": True, "arms": True, "provenance": True,
                   "aliases": False, "near_misses": False}
_GAIN_KEYS = {"K": True, "D": True}
_GRIPPER_KEYS = {
    "id": True, "label": True, "description": True, "material": True, "angle": True, "provenance": True,
    "aliases": False,
}


@dataclass(frozen=True, kw_only=True)
class ArmGains:
    """Validated translational gains of one arm, databases' (paper's) scale."""

    K: tuple[float, float, float]
    D: tuple[float, float, float]


@dataclass(frozen=True, kw_only=True)
class ImpedanceEntry:
    """One task of databases/impedance.json."""

    # Stable identifier; for the G1 scenes it is the scene name.
    id: str
    # The semantic task label a VLM would produce.
    label: str
    # Rich text: what is held, how, what the motion is. Stage 2 queries with label + this.
    description: str
    # Gains of the arms the task uses (one or both of common.types.ARMS).
    arms: Mapping[str, ArmGains]
    # Where the numbers come from ("source" is required, the rest free-form).
    provenance: Mapping[str, Any]
    # Other phrasings of the task by style (ALIAS_STYLES): each is one more vector of the entry.
    aliases: Mapping[str, tuple[str, ...]] = field(default_factory=lambda: MappingProxyType({}))
    # Requests that share the task's objects or motion but are not the task ("slice the
    # tomato"): indexed as rivals, so a query nearest to one of them abstains.
    near_misses: tuple[str, ...] = ()

    @property
    def index_text(self) -> str:
        """The main text embedded in the index for this entry."""
        return f"{self.label}. {self.description}"

    @property
    def index_texts(self) -> tuple[str, ...]:
        """Every text embedded for this entry: index_text first, then the aliases."""
        return (self.index_text,) + alias_texts(self.aliases)


@dataclass(frozen=True, kw_only=True)
class GripperEntry:
    """One object of databases/gripper.json."""

    id: str
    label: str
    description: str
    # Material class per arm holding it (one of MATERIALS).
    material: Mapping[str, str]
    # Finger closing angle per arm, radians, inside the envelope's joint limits.
    angle: Mapping[str, float]
    provenance: Mapping[str, Any]
    # Other names of the object by style (ALIAS_STYLES); each is one more vector.
    aliases: Mapping[str, tuple[str, ...]] = field(default_factory=lambda: MappingProxyType({}))
    near_misses: tuple[str, ...] = ()  # gripper entries have none (stage 1 rejects near misses)

    @property
    def index_text(self) -> str:
        materials = ", ".join(sorted(set(self.material.values())))
        return f"{self.label}. {self.description} Material: {materials}."

    @property
    def index_texts(self) -> tuple[str, ...]:
        return (self.index_text,) + alias_texts(self.aliases)


def alias_texts(aliases: Mapping[str, tuple[str, ...]]) -> tuple[str, ...]:
    """The aliases of an entry in file order (style by style)."""
    return tuple(a for style in aliases for a in aliases[style])


@dataclass(frozen=True, kw_only=True)
class Database:
    """Validated entries of one file, in file order, with the file's identity."""

    path: Path
    kind: str  # "impedance" or "gripper"
    entries: tuple
    # sha256 of the raw file bytes (cache key).
    sha256: str

    def __len__(self) -> int:
        return len(self.entries)

    def ids(self) -> tuple[str, ...]:
        return tuple(e.id for e in self.entries)

    def get(self, entry_id: str):
        for e in self.entries:
            if e.id == entry_id:
                return e
        raise KeyError(entry_id)

    def text_fingerprint(self) -> str:
        """sha256 over (id, indexed texts, near misses) of every entry: changes iff retrieval
        can change. Gains and angles are not part of it, so recalibrating numbers keeps the
        abstention calibration valid."""
        h = hashlib.sha256()
        for e in self.entries:
            h.update(e.id.encode())
            h.update(b"\0")
            for text in e.index_texts:
                h.update(text.encode())
                h.update(b"\0")
            for text in e.near_misses:
                h.update(b"near_miss:" + text.encode())
                h.update(b"\0")
        return h.hexdigest()


# ---------------------------------------------------------------------------- helpers


def _read_json(path: Path) -> tuple[Any, str]:
    """(the file's JSON, the sha256 of its bytes); one-line errors naming the file."""
    file = str(path)
    raw = read_bytes(path, file=file)
    return load_json(decode_utf8(raw, file=file), file=file), hashlib.sha256(raw).hexdigest()


def _strict_numbers(values: Any, *, name: str, n: int | None, where: str) -> Any:
    """The JSON types of a gain vector (n entries) or an angle (n None), without coercion:
    numbers only (not strings, not true/false), and representable as floats. The envelope
    check that follows sees exactly what the file holds."""
    items = values if n is not None else [values]
    if n is not None:
        if not isinstance(values, list):
            raise UserError(f"{where}: {name} must be a list of {n} numbers [x, y, z], got {values!r}"[:300])
        if len(values) != n:
            raise UserError(f"{where}: {name} must have {n} entries [x, y, z], got {len(values)}")
    for axis, x in zip("xyz" if n is not None else [""], items):
        if not is_number(x):
            raise UserError(f"{where}: {name}{axis} must be a number, got {x!r}"[:300])
        try:
            float(x)
        except OverflowError:
            raise UserError(f"{where}: {name}{axis} is an integer too large for a float") from None
    return values


def _gains(values: Any, *, name: str, upper: float, lower: float, where: str) -> tuple[float, float, float]:
    _strict_numbers(values, name=name, n=3, where=where)
    v = check_gain_vector(values, name=name, upper=upper, where=where)
    for axis, x in zip("xyz", v):
        if x < lower:
            raise UserError(f"{where}: {name}{axis}={x!r} below the database minimum {lower}")
    return v


def _check_keys(obj: Any, spec: Mapping[str, bool], *, where: str) -> None:
    if not isinstance(obj, dict):
        raise UserError(f"{where}: must be a JSON object, got {type(obj).__name__}")
    missing = [k for k, required in spec.items() if required and k not in obj]
    if missing:
        raise UserError(f"{where}: missing field {missing[0]!r}")
    unknown = sorted(set(obj) - set(spec))
    if unknown:
        raise UserError(f"{where}: unknown field {unknown[0]!r} (allowed: {', '.join(spec)})")


def _text(obj: dict, key: str, *, where: str) -> str:
    value = obj[key]
    if not isinstance(value, str) or not value.strip():
        raise UserError(f"{where}: field {key!r} must be a non-empty string")
    return value.strip()


def _entry_id(obj: dict, *, where: str) -> str:
    value = _text(obj, "id", where=where)
    if not ID_PATTERN.match(value):
        raise UserError(f"{where}: id {value!r} must match {ID_PATTERN.pattern}")
    return value


def _provenance(obj: dict, *, where: str) -> Mapping[str, Any]:
    prov = obj["provenance"]
    if isinstance(prov, str):
        prov = {"source": prov}
    if not isinstance(prov, dict):
        raise UserError(f"{where}: provenance must be an object with a 'source' string")
    if not isinstance(prov.get("source"), str) or not prov["source"].strip():
        raise UserError(f"{where}: provenance.source must be a non-empty string")
    return MappingProxyType(dict(prov))


def _per_arm(obj: dict, key: str, *, where: str) -> dict:
    value = obj[key]
    if not isinstance(value, dict) or not value:
        raise UserError(f"{where}: {key} must be a non-empty object keyed by arm {ARMS}")
    bad = sorted(set(value) - set(ARMS))
    if bad:
        raise UserError(f"{where}: {key}: unknown arm {bad[0]!r} (arms: {', '.join(ARMS)})")
    return value


def _entries(data: Any, *, path: Path, schema: str) -> list:
    _check_keys(data, _TOP_KEYS, where=str(path))
    if "units" in data and not isinstance(data["units"], str):
        raise UserError(f"{path}: units must be a string, got {type(data['units']).__name__}")
    if data["schema"] != schema:
        raise UserError(f"{path}: schema must be {schema!r}, got {data['schema']!r}")
    entries = data["entries"]
    if not isinstance(entries, list):
        raise UserError(f"{path}: entries must be a list")
    if not entries:
        raise UserError(f"{path}: empty database (no entries)")
    return entries


def _where(path: Path, i: int, obj: Any) -> str:
    if isinstance(obj, dict) and isinstance(obj.get("id"), str):
        return f"{path}: entries[{i}] ({obj['id']})"
    return f"{path}: entries[{i}]"


def _phrase(x: Any, *, where: str, field: str) -> str:
    """One alias or near-miss phrasing: one line of text, UTF-8, at most MAX_PHRASE_CHARS."""
    if not isinstance(x, str):
        raise error(where, field, f"must be a string, got {type(x).__name__}")
    text = x.strip()
    if not text:
        raise error(where, field, "must be a non-empty string")
    try:
        text.encode("utf-8")
    except UnicodeEncodeError as e:
        raise error(where, field, f"is not valid UTF-8 text (character {e.start}: {text[e.start]!r})") from None
    if any(ord(c) < 32 or ord(c) == 127 for c in text):
        raise error(where, field, "must be one line of text (no newlines or control characters)")
    if len(text) > MAX_PHRASE_CHARS:
        raise error(where, field,
                    f"is {len(text)} characters; at most {MAX_PHRASE_CHARS} (a phrasing, not a paragraph)")
    return " ".join(text.split())


def _phrase_list(value: Any, *, where: str, field: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not value:
        raise error(where, field, f"must be a non-empty list of strings, got {type(value).__name__}"
                    if not isinstance(value, list) else "must be a non-empty list of strings, got []")
    if len(value) > MAX_PHRASES:
        raise error(where, field, f"has {len(value)} phrasings; at most {MAX_PHRASES}")
    return tuple(_phrase(x, where=where, field=f"{field}[{j}]") for j, x in enumerate(value))


def _aliases(obj: dict, *, where: str) -> Mapping[str, tuple[str, ...]]:
    if "aliases" not in obj:
        return MappingProxyType({})
    value = obj["aliases"]
    if not isinstance(value, dict) or not value:
        raise error(where, "aliases", "must be a non-empty object keyed by style "
                    f"({', '.join(ALIAS_STYLES)}), each a list of strings")
    for style in value:
        if style not in ALIAS_STYLES:
            raise error(where, f"aliases.{style}", f"unknown style (styles: {', '.join(ALIAS_STYLES)})")
    return MappingProxyType({style: _phrase_list(v, where=where, field=f"aliases.{style}")
                             for style, v in value.items()})


def _near_misses(obj: dict, *, where: str) -> tuple[str, ...]:
    return _phrase_list(obj["near_misses"], where=where, field="near_misses") if "near_misses" in obj else ()


def _phrasings(e) -> list[tuple[str, str]]:
    """(field, text) of every phrasing of an entry: the label, the aliases, the near misses."""
    out = [("label", e.label)]
    out += [(f"aliases.{style}[{j}]", a) for style, texts in e.aliases.items() for j, a in enumerate(texts)]
    out += [(f"near_misses[{j}]", t) for j, t in enumerate(e.near_misses)]
    return out


def _no_shared_phrasings(entries: list, *, path: Path) -> None:
    """A phrasing (case and spacing aside) belongs to one entry, and is either a phrasing of
    the task or a near miss, never both: otherwise retrieval would have no margin to find."""
    seen: dict[str, tuple[int, str, bool]] = {}
    for i, e in enumerate(entries):
        for name, text in _phrasings(e):
            key = " ".join(text.lower().split())
            near = name.startswith("near_misses")
            if key in seen:
                j, first, first_near = seen[key]
                if j == i and near == first_near:
                    if "label" in (name, first):  # a `paper` alias may be the label itself
                        continue
                    raise error(f"{path}: entries[{i}] ({e.id})", name, f"{text!r} repeats {first}")
                other = "this entry's" if j == i else f"entries[{j}] ({entries[j].id})"
                raise error(f"{path}: entries[{i}] ({e.id})", name,
                            f"{text!r} is also {other} {first}: a phrasing must belong to one entry, "
                            "as a phrasing or as a near miss, not both")
            seen[key] = (i, name, near)


def _no_duplicates(entries: list, *, path: Path) -> None:
    seen: dict[str, int] = {}
    for i, e in enumerate(entries):
        if e.id in seen:
            raise UserError(f"{path}: entries[{i}]: duplicate id {e.id!r} (first at entries[{seen[e.id]}])")
        seen[e.id] = i


# ---------------------------------------------------------------------------- loaders


def parse_impedance(data: Any, *, path: Path, sha256: str = "") -> Database:
    entries = []
    for i, obj in enumerate(_entries(data, path=path, schema=IMPEDANCE_SCHEMA)):
        where = _where(path, i, obj)
        _check_keys(obj, _IMPEDANCE_KEYS, where=where)
        arms = {}
        for arm, gains in _per_arm(obj, "arms", where=where).items():
            w = f"{where}: arms.{arm}"
            _check_keys(gains, _GAIN_KEYS, where=w)
            arms[arm] = ArmGains(
                K=_gains(gains["K"], name="K", upper=K_MAX, lower=K_MIN, where=w),
                D=_gains(gains["D"], name="D", upper=D_MAX, lower=D_MIN, where=w),
            )
        entries.append(ImpedanceEntry(
            id=_entry_id(obj, where=where),
            label=_text(obj, "label", where=where),
            description=_text(obj, "description", where=where),
            arms=MappingProxyType({a: arms[a] for a in ARMS if a in arms}),
            provenance=_provenance(obj, where=where),
            aliases=_aliases(obj, where=where),
            near_misses=_near_misses(obj, where=where),
        ))
    _no_duplicates(entries, path=path)
    _no_shared_phrasings(entries, path=path)
    return Database(path=Path(path), kind="impedance", entries=tuple(entries), sha256=sha256)


def parse_gripper(data: Any, *, path: Path, sha256: str = "") -> Database:
    entries = []
    for i, obj in enumerate(_entries(data, path=path, schema=GRIPPER_SCHEMA)):
        where = _where(path, i, obj)
        _check_keys(obj, _GRIPPER_KEYS, where=where)
        angles = {
            arm: check_gripper_angle(_strict_numbers(a, name=f"angle.{arm}", n=None, where=where),
                                     where=f"{where}: angle.{arm}")
            for arm, a in _per_arm(obj, "angle", where=where).items()
        }
        materials = _per_arm(obj, "material", where=where)
        if set(materials) != set(angles):
            raise UserError(
                f"{where}: material and angle must name the same arms, got "
                f"{sorted(materials)} and {sorted(angles)}")
        for arm, m in materials.items():
            if not isinstance(m, str) or m not in MATERIALS:
                raise UserError(f"{where}: material.{arm} {m!r} not one of {', '.join(MATERIALS)}")
        entries.append(GripperEntry(
            id=_entry_id(obj, where=where),
            label=_text(obj, "label", where=where),
            description=_text(obj, "description", where=where),
            material=MappingProxyType({a: materials[a] for a in ARMS if a in materials}),
            angle=MappingProxyType({a: angles[a] for a in ARMS if a in angles}),
            provenance=_provenance(obj, where=where),
            aliases=_aliases(obj, where=where),
        ))
    _no_duplicates(entries, path=path)
    _no_shared_phrasings(entries, path=path)
    return Database(path=Path(path), kind="gripper", entries=tuple(entries), sha256=sha256)


def load_impedance(path: Path | str = IMPEDANCE_PATH) -> Database:
    """Reads and validates an impedance database; raises UserError on any problem."""
    data, sha = _read_json(Path(path))
    return parse_impedance(data, path=Path(path), sha256=sha)


def load_gripper(path: Path | str = GRIPPER_PATH) -> Database:
    """Reads and validates a gripper database; raises UserError on any problem."""
    data, sha = _read_json(Path(path))
    return parse_gripper(data, path=Path(path), sha256=sha)


# ---------------------------------------------------------------------------- fallback


@dataclass(frozen=True, kw_only=True)
class FallbackGains:
    """The gains used when retrieval abstains and for an arm a task does not use."""

    gains: ArmGains
    # Which validated entry/arm they come from, for the log and the note.
    origin: str


def most_compliant(impedance: Database) -> FallbackGains:
    """The most compliant validated gains of the database: the (K, D) pair of the arm entry
    with the smallest max(K); ties go to the larger min(D) (better damped), then to the
    first id alphabetically. Always a pair that passed the envelope and was validated as a
    whole, never a mix of values from different entries."""
    candidates = [
        (max(g.K), -min(g.D), e.id, arm, g)
        for e in impedance.entries for arm, g in e.arms.items()
    ]
    if not candidates:  # parse_impedance refuses empty databases; keep the message clear.
        raise UserError(f"{impedance.path}: empty database (no entries)")
    _, _, entry_id, arm, gains = min(candidates, key=lambda c: c[:4])
    return FallbackGains(gains=gains, origin=f"{entry_id}/{arm}")


def format_database(data) -> str:
    """The text of a database file in the shipped files' layout (2-space indent; lists of
    scalars and objects of number lists on one line), so that a program's edit (app.py
    calibrate) changes only the lines it means to."""
    import json

    def fmt(v, ind: int) -> str:
        sp = "  " * ind
        if isinstance(v, dict):
            if v and all(isinstance(x, list) and all(isinstance(y, (int, float)) for y in x) for x in v.values()):
                return "{" + ", ".join(f"{json.dumps(k)}: {fmt(x, 0)}" for k, x in v.items()) + "}"
            if not v:
                return "{}"
            return "{\n" + ",\n".join(f"{sp}  {json.dumps(k, ensure_ascii=False)}: {fmt(x, ind + 1)}"
                                      for k, x in v.items()) + "\n" + sp + "}"
        if isinstance(v, list):
            if all(not isinstance(x, (dict, list)) for x in v):
                return "[" + ", ".join(json.dumps(x, ensure_ascii=False) for x in v) + "]"
            return "[\n" + ",\n".join(f"{sp}  {fmt(x, ind + 1)}" for x in v) + "\n" + sp + "]"
        return json.dumps(v, ensure_ascii=False, allow_nan=False)

    return fmt(data, 0) + "\n"
