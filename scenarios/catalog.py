"""Every scenario name, both robots: `g1/NAME` (scenarios/g1/NAME.yaml) and `fetch/NAME`
(scenarios/fetch/NAME.yaml)."""
from __future__ import annotations

from common.errors import UserError
from scenarios.fetch.schema import list_scenarios as list_fetch
from scenarios.g1.schema import list_scenarios as list_g1


def all_scenarios() -> list[str]:
    return list_g1() + list_fetch()


def check_known(name: str) -> None:
    """One line naming the known scenarios when `name` is not one of them."""
    known = all_scenarios()
    if name not in known:
        raise UserError(f"unknown scenario {name!r}; known: {', '.join(known)}")
