"""The robots' run options, defined once: `app.py run` and `app.py eval` add the same table
(`add_robot_options`), refuse the other robot's options the same way (`check_robot_options`)
and turn what was given into the same typed spec (`spec_from_args`: diagrams/g1/spec.py,
diagrams/fetch/spec.py)."""
from __future__ import annotations

from dataclasses import dataclass, field

from common.errors import UserError
from diagrams.fetch.spec import FetchRunSpec
from diagrams.g1.spec import G1RunSpec
from scenarios.fetch.schema import AGENT_SPEC_HELP


@dataclass(frozen=True)
class Option:
    flag: str
    # The spec field it sets (and the argparse dest).
    dest: str
    kwargs: dict = field(default_factory=dict)

    @property
    def unset(self):
        """The value that means "not given"."""
        return False if self.kwargs.get("action") == "store_true" else None


G1_OPTIONS = (
    Option("--duration", "duration", dict(type=float, metavar="S", help="simulated seconds (default: the scenario's)")),
    Option("--label", "label", dict(metavar="TEXT",
                                    help="pin the task label (skips perception; retrieval still runs)")),
    Option("--pin-label", "pin_label", dict(action="store_true",
                                            help="pin the scenario's ground-truth label (evaluate control alone)")),
    Option("--vlm", "vlm", dict(metavar="embedded|hf:DIR",
                                help="perception backend reading the head camera (default: embedded)")),
    Option("--trust-remote-code", "trust_remote_code", dict(action="store_true",
                                                            help="allow a local model's own code (Molmo)")),
    Option("--gains", "gains", dict(action="append", metavar="[ARM:]K,D",
                                    help="override the retrieved impedance gains K, D, paper scale (e.g. right:2,1 "
                                         "or 4,1.5 for both arms, or Kx/Ky/Kz,Dx/Dy/Dz); repeatable")),
    Option("--gripper-angle", "gripper_angle", dict(action="append", metavar="[ARM:]RAD",
                                                    help="pin the gripper closing angle in radians (e.g. right:0.22); "
                                                         "repeatable")),
    Option("--control", "control", dict(choices=["position", "torque"], metavar="position|torque",
                                        help="arm control: impedance -> differential IK -> joint PD (position, "
                                             "default, the paper's) or torque-level Cartesian impedance (torque)")),
    Option("--perturb", "perturb", dict(action="append", metavar="height=M|shift=M|obstacle",
                                        help="model error the controller does not know: table top M metres higher "
                                             "(-: lower), objects shifted M metres in a seeded direction, a soft foam "
                                             "obstacle in the hand's path; repeatable, combinable "
                                             "(scenarios/g1/perturbation.py)")),
)
FETCH_OPTIONS = (
    Option("--agent", "agent", dict(help="the deciding agent: " + AGENT_SPEC_HELP + " (default: the scenario's)")),
    Option("--max-steps", "max_steps", dict(type=int, help="decision limit per episode (default: the scenario's)")),
)
OPTIONS = {"g1": G1_OPTIONS, "fetch": FETCH_OPTIONS}
# flag -> (spec field, the value that means "not given"), per robot.
G1_ONLY = {o.flag: (o.dest, o.unset) for o in G1_OPTIONS}
FETCH_ONLY = {o.flag: (o.dest, o.unset) for o in FETCH_OPTIONS}


def add_robot_options(parser) -> None:
    """Both robots' option groups, as `--help` lists them."""
    for robot, title in (("g1", "g1/... scenarios"), ("fetch", "fetch/... scenarios")):
        group = parser.add_argument_group(title)
        for o in OPTIONS[robot]:
            group.add_argument(o.flag, dest=o.dest, **o.kwargs)


def check_robot_options(args, robot: str, name: str) -> None:
    """Options of the other robot are an error, not ignored."""
    other = FETCH_ONLY if robot == "g1" else G1_ONLY
    given = [flag for flag, (dest, unset) in other.items() if getattr(args, dest, unset) != unset]
    if given:
        raise UserError(f"{name} is a {'G1' if robot == 'g1' else 'Fetch'} scenario: "
                        f"{', '.join(given)} {'does' if len(given) == 1 else 'do'} not apply to it")


def spec_from_args(args, name: str, robot: str, seed: int | None) -> G1RunSpec | FetchRunSpec:
    """The typed spec of one run of scenario `name` with the options in `args`."""
    check_robot_options(args, robot, name)
    cls = G1RunSpec if robot == "g1" else FetchRunSpec
    given = {o.dest: getattr(args, o.dest) for o in OPTIONS[robot] if getattr(args, o.dest, o.unset) != o.unset}
    return cls(scenario=name, seed=seed, **given)
