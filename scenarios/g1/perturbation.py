"""Model-error perturbations of a G1 scene: the world differs from what the plan assumes.

A scenario's plan (its waypoints, relative to the table and the objects) is resolved
against the nominal randomized instance; a perturbation then changes the world the plant
simulates, and nothing the controller knows:

* ``height``: the table top, with everything standing on it (fixtures and free objects),
  is this much higher (+) or lower (-) than the plan assumes. Objects held in a hand stay
  in the hand.
* ``shift``: the objects the hand works on are moved this far in the table plane, in a
  direction drawn from the instance's seed (`shift_direction`). Which objects move
  (`shifted_objects`): every free object standing on the table (not fixed, not in a hand);
  when the scene has no such object (its hand works on a fixture: the bumpy board, the
  cheese, the spill wiped by a held sponge), its fixtures move instead. Fixtures that are
  only targets (plates, a basket) stay where the plan puts them when free objects exist.
* ``obstacle``: a soft foam block (models/objects/foam_obstacle.sdf, compliant
  hydroelastic, E = 0.1 MPa) welded to the table in the active hand's path
  (`obstacle_pose`). It is visible to the head camera.

The shift direction and the obstacle pose are deterministic functions of the seed and the
nominal instance (numpy's default_rng on (seed, PERTURBATION_STREAM), a stream separate
from the randomization's, so perturbing never changes the nominal draw).
"""

import math
from dataclasses import dataclass, fields

import numpy as np

from common.errors import UserError
from common.validation import boolean, number

# The perturbation's own random stream: default_rng((seed, PERTURBATION_STREAM)).
PERTURBATION_STREAM = 13
# Largest |height| and shift [m] (the issue asks for 1-3 cm; 5 cm is the limit).
MAX_HEIGHT = 0.05
MAX_SHIFT = 0.05
# The obstacle's instance name in the plant and its model (models/objects/).
OBSTACLE_NAME = "foam_obstacle"
OBSTACLE_MODEL = "foam_obstacle.sdf"
# The 12 cm tall block of the "approach" rule: a 5 cm block before a grasp target stands
# below the descending hand (it passes over it); this one reaches into its path.
OBSTACLE_MODEL_TALL = "foam_obstacle_tall.sdf"
# Obstacle placement (obstacle_pose), world frame, heights above the nominal table top [m]:
# a segment between consecutive waypoints is a "sweep" when the hand point is at most
# SWEEP_HEIGHT above the table at both ends and it moves at least SWEEP_LENGTH sideways.
SWEEP_HEIGHT = 0.06
SWEEP_LENGTH = 0.04
# Without a sweep: the target is the first waypoint within TARGET_TOLERANCE of the arm's
# lowest; the approach direction comes from the last earlier waypoint at least
# APPROACH_MIN sideways from it; the obstacle's centre stands APPROACH_STANDOFF before
# the target on that line (its near face ~4.5 cm from the target point: clear of a
# 6 cm object, where the descending hand and forearm pass).
TARGET_TOLERANCE = 0.025
APPROACH_MIN = 0.01
APPROACH_STANDOFF = 0.06


@dataclass(kw_only=True)
class Perturbation:
    # The table top, with everything on it (fixtures and free objects), this much higher
    # (+) or lower (-) than the plan assumes [m], in [-0.05, 0.05]; 0: none.
    height: float = 0.0
    # How far the worked-on objects move in the table plane [m], in [0, 0.05], in a
    # direction drawn from the seed (free objects on the table; fixtures when there are
    # none); 0: none.
    shift: float = 0.0
    # True: a soft foam block welded to the table in the active hand's path.
    obstacle: bool = False

    def any(self) -> bool:
        return bool(self.height or self.shift or self.obstacle)


@dataclass(frozen=True, kw_only=True)
class AppliedPerturbation:
    """What a perturbation does to one instance (sample_instance computes it)."""

    # Table top offset [m] (Perturbation.height).
    height: float = 0.0
    # Shift distance [m], its unit direction (x, y) in world and its angle from +x [deg].
    shift: float = 0.0
    shift_direction: tuple[float, float] = (1.0, 0.0)
    shift_angle_deg: float = 0.0
    # Names of the objects the shift moves.
    shifted: tuple[str, ...] = ()
    # The obstacle's bottom-centre position in world for the nominal table [m] and its yaw
    # [rad] (it moves with `height`), or None without an obstacle.
    obstacle_xyz: tuple[float, float, float] | None = None
    obstacle_yaw: float = 0.0
    # How the obstacle was placed: "sweep" (middle of a low sideways segment) or "approach"
    # (before the target on the approach line); "" without an obstacle.
    obstacle_rule: str = ""

    @property
    def obstacle_model(self) -> str:
        """The obstacle's SDF file in models/objects/ (tall for the "approach" rule)."""
        return OBSTACLE_MODEL_TALL if self.obstacle_rule == "approach" else OBSTACLE_MODEL

    def object_shift(self, name: str) -> tuple[float, float, float]:
        """The (dx, dy, 0) the shift adds to object `name`'s placement."""
        if name not in self.shifted:
            return (0.0, 0.0, 0.0)
        return (self.shift * self.shift_direction[0], self.shift * self.shift_direction[1], 0.0)

    def obstacle_world_xyz(self) -> tuple[float, float, float] | None:
        """The obstacle's bottom centre in the perturbed world (on the raised or lowered table)."""
        if self.obstacle_xyz is None:
            return None
        x, y, z = self.obstacle_xyz
        return (x, y, z + self.height)

    def summary(self) -> dict:
        """What summary.json records."""
        out = {"height": self.height, "shift": self.shift}
        if self.shift:
            out.update(shift_direction=list(self.shift_direction), shift_angle_deg=self.shift_angle_deg,
                       shifted=list(self.shifted))
        out["obstacle"] = None if self.obstacle_xyz is None else {
            "name": OBSTACLE_NAME, "xyz": list(self.obstacle_world_xyz()), "yaw": self.obstacle_yaw,
            "rule": self.obstacle_rule, "model": self.obstacle_model}
        return out


def check_perturbation(p: Perturbation, *, file: str, field: str = "perturbation") -> None:
    """Ranges of a perturbation block; one line naming the file and the field."""
    number(p.height, file=file, field=f"{field}.height", lo=-MAX_HEIGHT, hi=MAX_HEIGHT, unit="m")
    number(p.shift, file=file, field=f"{field}.shift", lo=0.0, hi=MAX_SHIFT, unit="m")
    boolean(p.obstacle, file=file, field=f"{field}.obstacle")


def parse_perturb_options(texts: list[str] | None, base: Perturbation | None = None) -> Perturbation:
    """`--perturb` values (repeatable): `height=M`, `shift=M`, `obstacle` (or
    `obstacle=true|false`), applied over `base` (the scenario's own block). Bad text is a
    one-line UserError naming the option."""
    p = Perturbation(**{f.name: getattr(base, f.name) for f in fields(Perturbation)}) if base else Perturbation()
    seen = set()
    names = [f.name for f in fields(Perturbation)]
    for text in texts or []:
        key, eq, value = str(text).strip().partition("=")
        key = key.strip()
        where = f"--perturb {text!r}"
        if key not in names:
            raise UserError(f"{where}: unknown perturbation {key!r} (known: {', '.join(names)})")
        if key in seen:
            raise UserError(f"{where}: {key} given twice")
        seen.add(key)
        if key == "obstacle":
            choice = value.strip().lower() if eq else "true"
            if choice not in ("true", "false", "yes", "no", "1", "0"):
                raise UserError(f"{where}: obstacle takes no value or true/false, got {value!r}")
            p.obstacle = choice in ("true", "yes", "1")
            continue
        if not eq or not value.strip():
            raise UserError(f"{where}: needs a value in metres, e.g. {key}=0.02")
        try:
            x = float(value)
        except ValueError:
            raise UserError(f"{where}: {key} must be a number in metres, got {value!r}") from None
        setattr(p, key, x)
    check_perturbation(p, file="--perturb", field="perturbation")
    return p


def shift_direction(seed: int) -> tuple[float, float]:
    """The unit direction (x, y) of the shift for `seed`: uniform on the circle."""
    angle = float(np.random.default_rng((int(seed), PERTURBATION_STREAM)).uniform(0.0, 2.0 * math.pi))
    return (math.cos(angle), math.sin(angle))


def shifted_objects(objects) -> tuple[str, ...]:
    """Which scene objects (SceneObject list) the shift moves: the free objects on the
    table, or the fixtures when there is none (see the module docstring)."""
    on_table = [o for o in objects if o.relative_to == "table"]
    free = tuple(o.name for o in on_table if not o.fixed)
    return free or tuple(o.name for o in on_table if o.fixed)


def obstacle_pose(points, *, table_top_z: float) -> tuple[tuple[float, float, float], float, str]:
    """(bottom-centre xyz, yaw, rule) of the obstacle for the active arm's waypoint
    positions `points` (world, nominal instance, time order), on the table top.

    Rule "sweep": the first segment between consecutive waypoints with both ends at most
    SWEEP_HEIGHT above the table and at least SWEEP_LENGTH long sideways (wiping, following
    a surface): the obstacle stands at its middle, turned along it. Rule "approach"
    otherwise (reach, grasp, press): the target is the first waypoint within
    TARGET_TOLERANCE of the lowest; the approach direction u is from the last earlier
    waypoint at least APPROACH_MIN sideways from it (else +x: from the robot); the
    obstacle stands APPROACH_STANDOFF before the target, on -u, turned across u."""
    pts = [np.asarray(p, dtype=float) for p in points]
    if not pts:
        raise UserError("perturbation.obstacle: the scene has no active arm with waypoints")
    heights = [p[2] - table_top_z for p in pts]
    for a, b, ha, hb in zip(pts, pts[1:], heights, heights[1:]):
        d = b[:2] - a[:2]
        if max(ha, hb) <= SWEEP_HEIGHT and np.linalg.norm(d) >= SWEEP_LENGTH:
            mid = 0.5 * (a[:2] + b[:2])
            return (float(mid[0]), float(mid[1]), table_top_z), float(math.atan2(d[1], d[0])), "sweep"
    lowest = min(heights)
    k = next(i for i, h in enumerate(heights) if h <= lowest + TARGET_TOLERANCE)
    target = pts[k][:2]
    u = np.array([1.0, 0.0])
    for prev in reversed(pts[:k]):
        d = target - prev[:2]
        if np.linalg.norm(d) >= APPROACH_MIN:
            u = d / np.linalg.norm(d)
            break
    c = target - APPROACH_STANDOFF * u
    return (float(c[0]), float(c[1]), table_top_z), float(math.atan2(u[1], u[0])), "approach"


def realize(p: Perturbation, *, seed: int, objects, arm_points: dict, active: list[str],
            table_top_z: float) -> AppliedPerturbation | None:
    """The AppliedPerturbation of `p` for one instance (None when `p` does nothing).
    `arm_points`: side -> waypoint positions in world of the nominal instance (what the
    plan reaches for); `active`: the arms with a motion, the first is the obstacle's."""
    if not p.any():
        return None
    direction = shift_direction(seed)
    xyz, yaw, rule = (None, 0.0, "")
    if p.obstacle:
        if not active:
            raise UserError("perturbation.obstacle: the scene has no active arm with waypoints")
        xyz, yaw, rule = obstacle_pose(arm_points[active[0]], table_top_z=table_top_z)
    return AppliedPerturbation(
        height=float(p.height), shift=float(p.shift), shift_direction=direction,
        shift_angle_deg=float(math.degrees(math.atan2(direction[1], direction[0]))),
        shifted=shifted_objects(objects) if p.shift else (), obstacle_xyz=xyz, obstacle_yaw=yaw,
        obstacle_rule=rule)

