"""One Fetch episode as data: `FetchRunSpec` is the scenario, the seed and every option a user
can give (`app.py run`, `app.py eval` and the benchmarks all build one and hand it to
`diagrams.fetch.run.run`). `as_dict()` / `from_dict` are its form in an evaluation report (diagrams/spec_form.py);
`check()` raises the one-line UserError of a bad option before anything is built.
"""
from __future__ import annotations

from dataclasses import dataclass

from common.errors import UserError
from common.options import MAX_STEPS_MAX, check_int, check_seed
from diagrams.spec_form import ReportForm

ROBOT = "fetch"


@dataclass(frozen=True, kw_only=True)
class FetchRunSpec(ReportForm):
    # fetch/NAME or the path of a scenario YAML file.
    scenario: str
    # Episode seed: which home, objects and instruction (None: the scenario's own).
    seed: int | None = None
    # The deciding agent (scenarios/fetch/schema.py: AGENT_SPEC_HELP; None: the scenario's).
    agent: str | None = None
    # Decision limit per episode (None: the scenario's).
    max_steps: int | None = None

    robot = ROBOT

    def check(self):
        """The one-line errors of a bad option or scenario; returns the loaded scenario
        (`load_scenario`)."""
        self.check_options()
        scenario = self.load_scenario()
        if scenario.layout == "single_table" and self.seed is not None:
            raise UserError(f"{self.scenario}: --seed does not apply (layout single_table is one fixed room)")
        return scenario

    def check_options(self) -> None:
        """The one-line errors of a bad option value, without reading the scenario."""
        check_seed(self.seed)
        check_int(self.max_steps, "--max-steps", lo=1, hi=MAX_STEPS_MAX)

    def load_scenario(self):
        """The scenario file with this spec's seed, agent and max_steps applied."""
        from scenarios.catalog import resolve
        from scenarios.fetch.schema import load_scenario

        overrides = {k: v for k, v in (("agent", self.agent), ("seed", self.seed), ("max_steps", self.max_steps))
                     if v is not None}
        return load_scenario(resolve(self.scenario).path, overrides=overrides)
