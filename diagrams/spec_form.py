"""The report form of a typed run spec (diagrams/g1/spec.py, diagrams/fetch/spec.py): a spec
is written into an evaluation report as `{"robot": ..., "scenario": ..., <every other field
that differs from its default>}` (sequences as lists, integers as plain ints) and read back
with the same field names."""
from __future__ import annotations

import numbers
from dataclasses import fields

from common.errors import UserError


class ReportForm:
    """Mixin of a frozen run-spec dataclass with a `robot` class attribute and a `scenario` field."""

    robot: str = ""

    def as_dict(self) -> dict:
        out = {"robot": self.robot, "scenario": self.scenario}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "scenario" or value == f.default:
                continue
            if isinstance(value, tuple):
                value = list(value)
            elif isinstance(value, numbers.Integral) and not isinstance(value, bool):
                value = int(value)
            out[f.name] = value
        return out

    @classmethod
    def from_dict(cls, d: dict):
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known - {"robot"})
        if unknown:
            raise UserError(f"{cls.__name__}: unknown field {unknown[0]!r}")
        return cls(**{k: v for k, v in d.items() if k in known})
