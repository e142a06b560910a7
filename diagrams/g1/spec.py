"""One G1 run as data: `G1RunSpec` is the scenario, the seed and every option a user can give
(`app.py run`, `app.py eval`, `calibrate` and the benchmarks all build one and hand it to
`diagrams.g1.run.run`).

`as_dict()` / `from_dict` are its form in an evaluation report (diagrams/spec_form.py). `check()` raises
the one-line UserError a bad option would raise during the run, before anything is built.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

from common.envelope import D_MAX, K_MAX, check_gain_vector, check_gripper_angle
from common.errors import UserError
from common.options import check_duration, check_seed
from diagrams.spec_form import ReportForm

ROBOT = "g1"
# The arm control modes (--control); the first is the default.
CONTROL_MODES = ("position", "torque")


def parse_pins(gains: list[str] | tuple[str, ...] | None, angles: list[str] | tuple[str, ...] | None, base):
    """ControlParameters from `base` with --gains [ARM:]K,D (paper scale, isotropic, or
    [ARM:]Kx/Ky/Kz,Dx/Dy/Dz) and --gripper-angle [ARM:]RAD applied; both arms when ARM is
    omitted. Values are checked against the safety envelope (one-line errors)."""
    arms = {"left": base.left, "right": base.right}

    def split(text, flag):
        side, _, value = text.rpartition(":")
        if side and side not in arms:
            raise UserError(f"{flag} {text!r}: arm must be left or right")
        return ([side] if side else list(arms)), value

    for text in gains or []:
        sides, value = split(text, "--gains")
        parts = value.split(",")
        if len(parts) != 2:
            raise UserError(f"--gains {text!r}: expected [ARM:]K,D (e.g. right:2,1 or 2/2/4,1/1/2)")
        vecs = []
        for part, name, upper in ((parts[0], "K", K_MAX), (parts[1], "D", D_MAX)):
            try:
                nums = [float(x) for x in part.split("/")]
            except ValueError:
                raise UserError(f"--gains {text!r}: {name} must be numbers") from None
            vecs.append(check_gain_vector(nums * 3 if len(nums) == 1 else nums, name=name, upper=upper,
                                          where=f"--gains {text}"))
        for side in sides:
            arms[side] = replace(arms[side], K=vecs[0], D=vecs[1])
    for text in angles or []:
        sides, value = split(text, "--gripper-angle")
        angle = check_gripper_angle(value, where=f"--gripper-angle {text}")
        for side in sides:
            arms[side] = replace(arms[side], gripper_angle=angle)
    note = "pinned by --gains/--gripper-angle" if (gains or angles) else base.note
    return replace(base, left=arms["left"], right=arms["right"], note=note)


@dataclass(frozen=True, kw_only=True)
class G1RunSpec(ReportForm):
    """One G1 run. Perception reads the head camera with `vlm` (default: the embedded model)
    unless a label is pinned (`label`, or `pin_label`: the scenario's ground-truth label, to
    evaluate control alone)."""

    # g1/NAME or the path of a scenario YAML file.
    scenario: str
    # Randomization seed (None: the scenario's own).
    seed: int | None = None
    # A pinned task label (skips perception; retrieval still runs).
    label: str | None = None
    # Pin the scenario's ground-truth label.
    pin_label: bool = False
    # Perception backend: "embedded" or "hf:DIR" (None: embedded).
    vlm: str | None = None
    # Allow a local model's own code (Molmo).
    trust_remote_code: bool = False
    # --gains [ARM:]K,D texts, applied over what retrieval selected.
    gains: tuple[str, ...] = ()
    # --gripper-angle [ARM:]RAD texts.
    gripper_angle: tuple[str, ...] = ()
    # --perturb KIND[=VALUE] texts: model error the controller is not told.
    perturb: tuple[str, ...] = ()
    # Simulated seconds (None: the scenario's).
    duration: float | None = None
    # Arm control: "position" (impedance → differential IK → joint PD, the paper's) or
    # "torque" (torque-level Cartesian impedance, diagrams/g1/torque_control.py).
    control: str = "position"

    def __post_init__(self):
        for name in ("gains", "gripper_angle", "perturb"):
            object.__setattr__(self, name, tuple(getattr(self, name) or ()))

    robot = ROBOT

    # -- what the run reads ---------------------------------------------------------------------
    def check(self):
        """The one-line errors of a bad option or scenario, before anything is built; returns
        the scenario (`load_scenario`)."""
        self.check_options()
        return self.load_scenario()

    def check_options(self) -> None:
        """The one-line errors of a bad option (values, options that exclude each other),
        without reading the scenario."""
        check_seed(self.seed)
        check_duration(self.duration)
        if self.control not in CONTROL_MODES:
            raise UserError(f"--control must be one of {', '.join(CONTROL_MODES)}, got {self.control!r}")
        if self.label is not None and not self.label.strip():
            raise UserError("--label must not be empty")
        if self.label is not None and self.pin_label:
            raise UserError("--label and --pin-label exclude each other")
        if (self.label is not None or self.pin_label) and self.vlm is not None:
            raise UserError("--label and --vlm exclude each other (a pinned label skips perception)")
        if self.gains or self.gripper_angle:
            from diagrams.g1.pipeline import default_control_parameters
            from models.g1.config import load_station_config
            parse_pins(self.gains, self.gripper_angle, default_control_parameters(load_station_config()))

    def load_scenario(self):
        """The scenario with this spec's perturbations and duration applied."""
        from scenarios.catalog import resolve
        from scenarios.g1.schema import load_scenario_file, with_overrides, with_perturbation

        scenario = with_perturbation(load_scenario_file(resolve(self.scenario).path), list(self.perturb))
        if self.duration is not None:
            scenario = with_overrides(scenario, duration=self.duration)
        return scenario

    def parameter_source(self, scenario):
        """Where the task, gains and gripper angle come from (diagrams/g1/pipeline.py)."""
        from diagrams.g1.pipeline import ParameterSource

        label = scenario.ground_truth.task_label if self.pin_label else self.label
        pins = None
        if self.gains or self.gripper_angle:
            pins = lambda p: parse_pins(self.gains, self.gripper_angle, p)  # noqa: E731
        return ParameterSource(label=label, vlm=None if label is not None else (self.vlm or "embedded"),
                               pins=pins, trust_remote_code=self.trust_remote_code)
