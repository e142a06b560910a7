"""The pose graph: eight pre-mapped scene frames per episode (two of the task's receptacles,
six from random navigable poses at least 2 m from those), each with RGB, depth, labels and
the camera pose, rendered at episode start with the station's own head camera.

Frames are numbered from 1 in a seeded random order (so the receptacles' frames are not
always 1 and 2). The frames are large, read-only arrays in a frozen `PoseGraph`: the
top-level diagram carries it as data (a ConstantValueSource "scene_frames" feeding the
agent's and the dispatcher's `scene_frames` inputs). It is immutable, so Drake's copies of
it (AbstractValue clones) return the same object and cost nothing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from models.fetch.robot import ARM8, TUCK
from scenarios.fetch.homes import (
    Episode,
    OccupancyGrid,
    approach_point,
    navigable_component,
)
from skills.fetch.geometry import head_look_at
from skills.fetch.types import Immutable

NUM_FRAMES = 8
MIN_RANDOM_DISTANCE = 2.0  # random frames stand at least this far from the receptacle frames [m]


@dataclass(frozen=True, kw_only=True)
class FrameSpec:
    # Base pose (x, y, yaw) [m, rad], head (pan, tilt) [rad], and torso height [m].
    base: tuple[float, float, float]
    head: tuple[float, float]
    torso: float
    # "start_receptacle", "goal_receptacle" or "random".
    kind: str
    # The world point the frame looks at [m].
    look_at: tuple[float, float, float]


@dataclass(frozen=True, kw_only=True, eq=False)
class SceneFrame(Immutable):
    # 1-based frame id, as used by search_scene_frame.
    index: int
    spec: FrameSpec
    # Camera pose X_WC (4x4) in Drake's camera convention (+z forward, +x right, +y down).
    X_WC: np.ndarray
    # RGB (H, W, 3) uint8, depth (H, W) float32 [m] (inf where nothing), label (H, W) int32.
    rgb: np.ndarray
    depth: np.ndarray
    label: np.ndarray


@dataclass(frozen=True, kw_only=True, eq=False)
class PoseGraph(Immutable):
    """The episode's scene frames, rendered once (render_pose_graph) before the simulation
    starts; frozen (a tuple of frames with read-only arrays)."""

    frames: tuple[SceneFrame, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "frames", tuple(self.frames))

    def frame(self, index: int) -> SceneFrame | None:
        if 1 <= index <= len(self.frames):
            return self.frames[index - 1]
        return None

    def index_of(self, kind: str) -> int:
        for f in self.frames:
            if f.spec.kind == kind:
                return f.index
        return 0


FRAME_TORSO = 0.30


def _receptacle_frame(episode: Episode, grid: OccupancyGrid, comp: np.ndarray, point, furniture_name: str,
                      kind: str, rng) -> FrameSpec:
    f = episode.home.furniture_named(furniture_name)
    front = np.array([math.cos(f.yaw), math.sin(f.yaw)])
    candidates = []
    for dist in (1.5, 1.3, 1.7, 1.1, 1.9, 0.9):
        for ang in (0.0, 0.3, -0.3, 0.6, -0.6):
            c, s = math.cos(ang), math.sin(ang)
            d = np.array([c * front[0] - s * front[1], s * front[0] + c * front[1]])
            p = np.asarray(point[:2]) + dist * d
            if comp[grid.cell(p)] and grid.segment_clear(p, point[:2], grid=grid.walls):
                candidates.append(p)
        if candidates:
            break
    if not candidates:
        p = approach_point(f, grid)
        candidates.append(np.asarray(p))
    p = candidates[0]
    yaw = math.atan2(point[1] - p[1], point[0] - p[0])
    head = head_look_at(p, yaw, FRAME_TORSO, point)
    return FrameSpec(base=(float(p[0]), float(p[1]), float(yaw)), head=head, torso=FRAME_TORSO,
                     kind=kind, look_at=tuple(float(v) for v in point))


def sample_frame_specs(episode: Episode, grid: OccupancyGrid, place_spot) -> list[FrameSpec]:
    """The eight frame poses (ordered by frame id), deterministic in the episode seed."""
    rng = np.random.default_rng([episode.seed, 9])
    target = episode.target_object
    start_f = episode.home.furniture_named(episode.start_receptacle)
    comp = navigable_component(grid, approach_point(start_f, grid))
    p_obj = (target.x, target.y, start_f.height + target.height / 2)
    specs = [_receptacle_frame(episode, grid, comp, p_obj, episode.start_receptacle, "start_receptacle", rng),
             _receptacle_frame(episode, grid, comp, place_spot, episode.goal_receptacle, "goal_receptacle", rng)]
    anchors = [np.array(s.base[:2]) for s in specs]
    cells = np.argwhere(comp)
    rng.shuffle(cells)
    for ij in cells:
        if len(specs) == NUM_FRAMES:
            break
        p = grid.point(ij)
        if min(np.linalg.norm(p - a) for a in anchors) < MIN_RANDOM_DISTANCE:
            continue
        if any(np.linalg.norm(p - np.array(s.base[:2])) < 1.0 for s in specs[2:]):
            continue
        # Look at a random piece of furniture visible without crossing a wall, else ahead.
        seen = [f for f in episode.home.furniture
                if grid.segment_clear(p, (f.x, f.y), grid=grid.walls) and math.hypot(f.x - p[0], f.y - p[1]) > 1.0]
        if seen:
            f = seen[int(rng.integers(len(seen)))]
            look = (f.x, f.y, f.height)
        else:
            yaw0 = rng.uniform(-math.pi, math.pi)
            look = (p[0] + 2 * math.cos(yaw0), p[1] + 2 * math.sin(yaw0), 0.5)
        yaw = math.atan2(look[1] - p[1], look[0] - p[0])
        head = head_look_at(p, yaw, FRAME_TORSO, look)
        specs.append(FrameSpec(base=(float(p[0]), float(p[1]), float(yaw)), head=head, torso=FRAME_TORSO,
                               kind="random", look_at=tuple(float(v) for v in look)))
    while len(specs) < NUM_FRAMES:  # tiny homes: relax the distance rule, keep the count
        p = grid.point(cells[int(rng.integers(len(cells)))])
        specs.append(FrameSpec(base=(float(p[0]), float(p[1]), float(rng.uniform(-math.pi, math.pi))),
                               head=(0.0, 0.5), torso=FRAME_TORSO, kind="random", look_at=(0.0, 0.0, 0.0)))
    order = rng.permutation(NUM_FRAMES)
    return [specs[i] for i in order]


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def frame_positions(spec: FrameSpec, q, q_index: dict) -> np.ndarray:
    """The robot's positions (JOINTS order) for rendering a frame: `q` (the station's default
    positions) with the frame's base pose, the arm tucked, its torso and head."""
    q = np.array(q, dtype=float)
    qi = q_index
    q[qi["base_x_joint"]], q[qi["base_y_joint"]], q[qi["base_yaw_joint"]] = spec.base
    for n, v in zip(ARM8, TUCK):
        q[qi[n]] = v
    q[qi["torso_lift_joint"]] = spec.torso
    q[qi["head_pan_joint"]], q[qi["head_tilt_joint"]] = spec.head
    return q


def render_pose_graph(station, specs: list[FrameSpec], *, kinematics) -> PoseGraph:
    """Renders each frame with the station's head camera (its exported image ports), the
    robot standing at the frame's pose with the arm tucked, in a scratch context of the
    station Diagram (`station.diagram`, before it is composed into the top-level diagram).
    `kinematics` (a FetchKinematics) gives the camera pose; returns the frozen PoseGraph."""
    context = station.diagram.CreateDefaultContext()
    plant, fetch = station.plant, station.fetch
    pc = plant.GetMyMutableContextFromRoot(context)
    color = station.diagram.GetOutputPort("head_camera_color_image")
    depth_port = station.diagram.GetOutputPort("head_camera_depth_image")
    label_port = station.diagram.GetOutputPort("head_camera_label_image")
    qi = kinematics.q_index
    frames = []
    for k, spec in enumerate(specs, start=1):
        q = frame_positions(spec, plant.GetPositions(pc, fetch), qi)
        plant.SetPositions(pc, fetch, q)
        rgb = np.array(color.Eval(context).data)[:, :, :3].copy()
        depth = np.array(depth_port.Eval(context).data)[:, :, 0].copy()
        label = np.array(label_port.Eval(context).data)[:, :, 0].astype(np.int32)
        X_WC = kinematics.X_WC(q).GetAsMatrix4()
        frames.append(SceneFrame(index=k, spec=spec, X_WC=_frozen(X_WC), rgb=_frozen(rgb), depth=_frozen(depth),
                                 label=_frozen(label)))
    return PoseGraph(frames=tuple(frames))
