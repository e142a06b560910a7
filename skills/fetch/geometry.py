"""Camera geometry for the Fetch skills (plain numpy): pinhole projection/backprojection in
Drake's camera convention (frame C: +x right, +y down, +z forward), box-to-3D grounding for
nav / pick / place (grasp point, grasp yaw from the object's top outline, sphere fit, the
height of obstacles beside the object), and head look-at angles.

Everything here works from a box and a depth image, as a VLM-driven skill must; nothing
reads the simulator's ground truth.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.angles import wrap_angle
from vlm.fetch.owmm_schema import box_to_pixels


@dataclass(frozen=True, kw_only=True)
class Intrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @staticmethod
    def from_fov_y(width: int, height: int, fov_y: float) -> "Intrinsics":
        """Matches pydrake CameraInfo(width, height, fov_y)."""
        fy = height / 2.0 / math.tan(fov_y / 2.0)
        return Intrinsics(width=width, height=height, fx=fy, fy=fy,
                          cx=width / 2.0 - 0.5, cy=height / 2.0 - 0.5)

    @staticmethod
    def from_camera_info(info) -> Intrinsics:
        """From a pydrake CameraInfo (e.g. the head camera's, made by its CameraConfig)."""
        return Intrinsics(width=info.width(), height=info.height(), fx=info.focal_x(), fy=info.focal_y(),
                          cx=info.center_x(), cy=info.center_y())


def project(K: Intrinsics, X_WC: np.ndarray, p_W) -> tuple[float, float, float]:
    """World point -> (u, v, depth z_C). X_WC is a 4x4 homogeneous matrix."""
    X_CW = np.linalg.inv(X_WC)
    p_C = X_CW[:3, :3] @ np.asarray(p_W, dtype=float) + X_CW[:3, 3]
    z = p_C[2]
    if z <= 1e-9:
        return (float("nan"), float("nan"), float(z))
    return (K.fx * p_C[0] / z + K.cx, K.fy * p_C[1] / z + K.cy, float(z))


def backproject(K: Intrinsics, X_WC: np.ndarray, u: float, v: float, depth: float) -> np.ndarray:
    """Pixel (u, v) with depth (distance along +z_C) -> world point."""
    p_C = np.array([(u - K.cx) / K.fx * depth, (v - K.cy) / K.fy * depth, depth])
    return X_WC[:3, :3] @ p_C + X_WC[:3, 3]


def backproject_image(K: Intrinsics, X_WC: np.ndarray, depth: np.ndarray, u1, v1, u2, v2) -> np.ndarray:
    """All valid pixels of a pixel box -> Nx3 world points."""
    d = depth[v1:v2, u1:u2]
    # (NaN and inf fail the range test; the pixels in row-major order, as a boolean mask
    # of the box gives them.)
    vv, uu = np.nonzero((d > 0.05) & (d < 20.0))
    d = d[vv, uu]
    p_C = np.empty((len(d), 3))
    p_C[:, 0] = ((np.arange(u1, u2) - K.cx) / K.fx)[uu] * d
    p_C[:, 1] = ((np.arange(v1, v2) - K.cy) / K.fy)[vv] * d
    p_C[:, 2] = d
    return p_C @ X_WC[:3, :3].T + X_WC[:3, 3]


def box_centre_point(K: Intrinsics, X_WC: np.ndarray, depth: np.ndarray, box) -> np.ndarray | None:
    """Backprojects the centre of a 0..1000 box. Uses the median depth of a small window
    around the centre (robust to a pixel on an edge); None if no valid depth there."""
    u1, v1, u2, v2 = box_to_pixels(box, K.width, K.height)
    uc, vc = 0.5 * (u1 + u2 - 1), 0.5 * (v1 + v2 - 1)
    r = 2
    iu, iv = int(round(uc)), int(round(vc))
    win = depth[max(0, iv - r):iv + r + 1, max(0, iu - r):iu + r + 1]
    win = win[np.isfinite(win) & (win > 0.05) & (win < 20.0)]
    if win.size == 0:
        return None
    return backproject(K, X_WC, uc, vc, float(np.median(win)))


@dataclass(frozen=True, kw_only=True)
class GraspEstimate:
    # Grasp point for the tool frame (between the fingertips) in W [m].
    p_WG: tuple[float, float, float]
    # Estimated supporting-surface height and object top height [m].
    surface_z: float
    top_z: float
    # Tool yaw of the top-down grasp [rad]: the fingers close along (-sin yaw, cos yaw) (the
    # tool y axis of models/fetch/robot.tool_rotation). None: no preference (the arm keeps
    # the base's yaw).
    yaw: float | None = None
    # Shape of the object's top face as seen from above: "rectangle" (a box: the grasp closes
    # across its short side) or "round" (cylinder, sphere: any yaw holds).
    top_shape: str = "round"
    # Width of the object between the fingers (rectangle: its short side; round: its
    # diameter) [m].
    width: float = 0.0
    # True when the object's visible surface fits a sphere resting on the surface; the grasp
    # point is then at its fitted centre, the equator.
    sphere: bool = False
    # Highest obstacle (not the object) near the object on the robot's side of it [m]: the open
    # fingertips on the way in, the object's bottom on the way out, must pass above it
    # (None: nothing there).
    clear_z: float | None = None


# The open gripper seen from above, in the tool's (closing, across) axes: the fingers reach
# 0.065 m each side along the closing axis, the palm 0.063; both are about 0.04 m across.
GRIPPER_HALF_EXTENT = (0.068, 0.042)


def yaw_near(yaw: float, reference: float) -> float:
    """The grasp yaw equivalent to `yaw` (a two-finger grasp is the same turned by pi) that is
    closest to `reference`, i.e. within pi/2 of it."""
    return reference + wrap_angle(2 * (yaw - reference)) / 2


def closing_yaw(direction_xy) -> float:
    """Tool yaw whose fingers close along a horizontal direction."""
    return math.atan2(-float(direction_xy[0]), float(direction_xy[1]))


def min_area_rectangle(xy: np.ndarray) -> tuple[np.ndarray, float, float, float, float] | None:
    """Smallest-area rectangle around 2-D points (rotating calipers over the convex hull):
    (centre, angle of its first side, length of the first side, of the second, hull area /
    rectangle area). None for fewer than 3 points or collinear points."""
    from scipy.spatial import ConvexHull, QhullError

    if len(xy) < 3:
        return None
    try:
        hull = ConvexHull(xy)
    except (QhullError, ValueError):
        return None
    h = xy[hull.vertices]
    best = None
    for k in range(len(h)):
        e = h[(k + 1) % len(h)] - h[k]
        n = float(np.hypot(*e))
        if n < 1e-9:
            continue
        a = e / n
        b = np.array([-a[1], a[0]])
        pa, pb = h @ a, h @ b
        area = (pa.max() - pa.min()) * (pb.max() - pb.min())
        if best is None or area < best[0]:
            c = a * (pa.max() + pa.min()) / 2 + b * (pb.max() + pb.min()) / 2
            best = (area, c, math.atan2(a[1], a[0]), pa.max() - pa.min(), pb.max() - pb.min())
    if best is None or best[0] <= 0:
        return None
    area, c, angle, la, lb = best
    return c, angle, float(la), float(lb), float(hull.volume / area)


def gripper_clearance(xy_obstacles: np.ndarray, p_xy, yaw: float,
                      half_extent: tuple[float, float] = GRIPPER_HALF_EXTENT) -> float:
    """Smallest horizontal distance from obstacle points to the open gripper's footprint (a
    rectangle centred at p_xy, its first axis along the closing direction of `yaw`) [m];
    inf without obstacles, 0 for a point inside the footprint."""
    if len(xy_obstacles) == 0:
        return math.inf
    c_ax = np.array([-math.sin(yaw), math.cos(yaw)])
    a_ax = np.array([c_ax[1], -c_ax[0]])
    d = xy_obstacles - np.asarray(p_xy, dtype=float)
    du = np.maximum(np.abs(d @ c_ax) - half_extent[0], 0.0)
    dv = np.maximum(np.abs(d @ a_ax) - half_extent[1], 0.0)
    return float(np.min(np.hypot(du, dv)))


def fit_sphere(pts: np.ndarray) -> tuple[np.ndarray, float, float] | None:
    """Least-squares sphere through 3-D points (|p|^2 = 2 p.c + r^2 - |c|^2, linear in c):
    (centre, radius, rms radial residual), or None for fewer than 10 points."""
    if len(pts) < 10:
        return None
    o = pts.mean(axis=0)  # centred: well conditioned far from the world origin
    d = pts - o
    A = np.hstack([2 * d, np.ones((len(d), 1))])
    b = np.sum(d * d, axis=1)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    c = sol[:3]
    r2 = sol[3] + c @ c
    if r2 <= 0:
        return None
    r = math.sqrt(r2)
    rms = float(np.sqrt(np.mean((np.linalg.norm(d - c, axis=1) - r) ** 2)))
    return c + o, r, rms


def surroundings(K: Intrinsics, X_WC: np.ndarray, depth: np.ndarray, p_W, *, radius: float,
                 core: float) -> np.ndarray:
    """Points of the whole depth image whose horizontal distance to p_W is in [core, radius]
    (Nx3, world): what stands around an object or a place spot."""
    p = np.asarray(p_W, dtype=float)
    # Only the image rows / columns that can see the disc (its bounding box, projected).
    corners = [project(K, X_WC, (p[0] + dx, p[1] + dy, p[2] + dz))
               for dx in (-radius, radius) for dy in (-radius, radius) for dz in (-0.3, 1.2)]
    us = [c[0] for c in corners if np.isfinite(c[0])]
    vs = [c[1] for c in corners if np.isfinite(c[1])]
    if len(us) < len(corners):
        u1, v1, u2, v2 = 0, 0, K.width, K.height
    else:
        u1, u2 = max(0, int(math.floor(min(us)))), min(K.width, int(math.ceil(max(us))) + 1)
        v1, v2 = max(0, int(math.floor(min(vs)))), min(K.height, int(math.ceil(max(vs))) + 1)
    if u2 <= u1 or v2 <= v1:
        return np.zeros((0, 3))
    pts = backproject_image(K, X_WC, depth, u1, v1, u2, v2)
    r = np.linalg.norm(pts[:, :2] - p[:2], axis=1)
    return pts[(r >= core) & (r <= radius)]


def obstacle_height(K: Intrinsics, X_WC: np.ndarray, depth: np.ndarray, p_W, *, radius: float = 0.40,
                    core: float = 0.0, behind: float = 0.05, above: float = 0.01,
                    min_points: int = 5, robot_xy=None, robot_radius: float = 0.50) -> float | None:
    """Height of the highest thing standing within `radius` of p_W (horizontally): the region
    the arm swings through between the robot's carry posture and p_W. Left out: points more
    than `behind` past p_W seen from the camera (the arm never goes there), within the `core`
    radius (the object itself), within `robot_radius` of the robot's base axis `robot_xy`
    (the robot's own arm, and the held object, in the view), and not more than `above` over
    p_W's height. The `min_points`-th highest such point [m], or None."""
    pts = surroundings(K, X_WC, depth, p_W, radius=radius, core=core)
    p = np.asarray(p_W, dtype=float)
    view = p[:2] - X_WC[:2, 3]
    n = float(np.linalg.norm(view))
    if n > 1e-6 and len(pts):
        pts = pts[(pts[:, :2] - p[:2]) @ (view / n) <= behind]
    if robot_xy is not None and len(pts):
        pts = pts[np.linalg.norm(pts[:, :2] - np.asarray(robot_xy, dtype=float)[:2], axis=1) > robot_radius]
    z = pts[:, 2][pts[:, 2] > p[2] + above] if len(pts) else np.zeros(0)
    if len(z) < min_points:
        return None
    return float(np.partition(z, len(z) - min_points)[len(z) - min_points])


def estimate_grasp(K: Intrinsics, X_WC: np.ndarray, depth: np.ndarray, box, *,
                   neighbourhood: float = 0.15, grasp_depth: float = 0.035,
                   min_clearance: float = 0.025, base_yaw: float | None = None, robot_xy=None,
                   rectangle_fill: float = 0.85, square_ratio: float = 1.15,
                   max_width: float = 0.085, yaw_clearance: float = 0.03) -> GraspEstimate | None:
    """Box + depth -> a top-down grasp (point, yaw, obstacle height).

    Backprojects the box, keeps points within `neighbourhood` of the box-centre point, takes
    the object top as the high percentile of their heights and the surface as the most
    populated height level below it. The top face (points within 1.5 cm of the top) gives
    the grasp xy and the yaw: the smallest rectangle around its outline (on a 2 mm raster, so
    the perspective's uneven point density does not matter); when the outline fills that
    rectangle (`rectangle_fill`, a disc fills pi/4) the object is a box, grasped at the
    rectangle's centre with the fingers closing across its short side; otherwise it is round,
    grasped at the top face's centroid with any yaw. Among the yaws that hold (both sides of
    a square box; every 15 degrees for a round object) the one nearest `base_yaw` (the arm's
    natural yaw; default: the camera's heading) whose open-gripper footprint keeps
    `yaw_clearance` from the obstacles beside the object wins. The grasp height is
    `grasp_depth` below the top, the equator for a sphere, and at least `min_clearance`
    above the surface. `clear_z` is the highest obstacle around the object on the robot's
    side (obstacle_height; `robot_xy`, the base position, leaves the robot's own arm out).
    """
    centre = box_centre_point(K, X_WC, depth, box)
    if centre is None:
        return None
    u1, v1, u2, v2 = box_to_pixels(box, K.width, K.height)
    pts = backproject_image(K, X_WC, depth, u1, v1, u2, v2)
    if len(pts) < 5:
        return None
    near = pts[np.linalg.norm(pts[:, :2] - centre[:2], axis=1) < neighbourhood]
    if len(near) < 5:
        return None
    z = near[:, 2]
    top = float(np.percentile(z, 99))
    # The surface from the box and a margin of half its size around it: an agent's box can
    # stop above the object's bottom and hold no surface pixel (seed 900045).
    mu, mv = (u2 - u1) // 2, (v2 - v1) // 2
    wide = backproject_image(K, X_WC, depth, max(0, u1 - mu), max(0, v1 - mv), min(K.width, u2 + mu),
                             min(K.height, v2 + mv))
    wide = wide[np.linalg.norm(wide[:, :2] - centre[:2], axis=1) < neighbourhood]
    surface = _surface_height(wide[:, 2] if len(wide) >= 5 else z, top)
    if top - surface < 0.02:
        return None  # nothing stands out of the surface here
    top_pts = near[z > top - 0.015]
    xy = top_pts[:, :2].mean(axis=0)
    # The object: what stands above the surface around the top face.
    body = near[(z > surface + 0.008) & (np.linalg.norm(near[:, :2] - xy, axis=1) < 0.075)]
    if base_yaw is None:
        base_yaw = math.atan2(X_WC[1, 2], X_WC[0, 2])  # the camera's heading
    # Top outline -> rectangle or round.
    cells = np.unique(np.floor(top_pts[:, :2] / 0.002).astype(np.int64), axis=0)
    rect = min_area_rectangle((cells + 0.5) * 0.002)
    shape, width, candidates = "round", 0.0, []
    if rect is not None and rect[4] >= rectangle_fill:
        c, angle, la, lb, _ = rect
        side_a = np.array([math.cos(angle), math.sin(angle)])
        side_b = np.array([-side_a[1], side_a[0]])
        short, long_ = (side_a, side_b) if la <= lb else (side_b, side_a)
        ls, ll = min(la, lb), max(la, lb)
        shape, width, xy = "rectangle", ls, c
        candidates = [closing_yaw(short)]
        if ll <= square_ratio * ls and ll <= max_width:
            candidates.append(closing_yaw(long_))  # a square top: either side
    # Extent of the object's body around the grasp axis (for the round width / sphere test).
    radial = np.linalg.norm(body[:, :2] - xy, axis=1) if len(body) else np.zeros(1)
    diameter = 2.0 * float(np.percentile(radial, 98))
    height = top - surface
    sphere = False
    if shape == "round":
        width = diameter
        candidates = [base_yaw + k * math.pi / 12 for k in (0, 1, -1, 2, -2, 3, -3, 4, -4, 5, -5, 6)]
        fit = fit_sphere(body)
        if fit is not None:
            c, r, rms = fit
            # A sphere: its visible surface fits one (a cylinder's does not), resting on the
            # surface, as tall as its diameter. Its centre from the fit is unbiased (the top
            # points' centroid leans towards the camera: the far side of the cap is hidden).
            sphere = (rms < 0.002 and abs(2 * r - height) < 0.2 * height and abs(c[2] - r - surface) < 0.01)
            if sphere:
                xy, equator = c[:2], float(c[2])
    candidates = [yaw_near(c, base_yaw) for c in candidates]
    if shape == "rectangle":
        candidates.sort(key=lambda c: abs(c - base_yaw))
    if sphere:
        # Flat vertical pads touch a sphere at its equator: put it 5 mm under the grip point
        # (the fingertips reach 19 mm lower).
        gz = max(equator + 0.005, surface + min_clearance)
    else:
        gz = max(top - grasp_depth, surface + min_clearance)
    # Obstacles beside the object at the fingers' height decide between the candidate yaws.
    core = max(0.5 * diameter + 0.012, 0.04)
    around = surroundings(K, X_WC, depth, (xy[0], xy[1], gz), radius=0.16, core=core)
    if len(around):
        around = around[around[:, 2] > max(gz - 0.025, surface + 0.01)]
    clearances = [gripper_clearance(around[:, :2], xy, c) if len(around) else math.inf for c in candidates]
    ok = [c for c, d in zip(candidates, clearances) if d >= yaw_clearance]
    yaw = ok[0] if ok else candidates[int(np.argmax(clearances))]
    if shape == "round" and ok and yaw == candidates[0]:
        yaw_out = None  # no preference: the arm keeps its own yaw
    else:
        yaw_out = float(yaw)
    clear = obstacle_height(K, X_WC, depth, (xy[0], xy[1], surface), core=core, robot_xy=robot_xy)
    return GraspEstimate(p_WG=(float(xy[0]), float(xy[1]), gz), surface_z=surface, top_z=top,
                         yaw=yaw_out, top_shape=shape, width=float(width), sphere=bool(sphere),
                         clear_z=clear)


def _surface_height(z: np.ndarray, top: float) -> float:
    """The supporting surface under an object: the most populated 1 cm height bin below the
    object's top (the surface is a plane, the object's sides spread over many heights, and a
    few floor points past a table edge do not outvote it)."""
    below = z[z < top - 0.015]
    if len(below) < 5:
        return float(np.percentile(z, 3))
    edges = np.arange(below.min(), below.max() + 0.02, 0.01)
    counts, edges = np.histogram(below, bins=edges)
    k = int(np.argmax(counts))
    level = below[(below >= edges[k] - 0.005) & (below <= edges[k + 1] + 0.005)]
    return float(np.median(level))


def estimate_place(K: Intrinsics, X_WC: np.ndarray, depth: np.ndarray, box) -> tuple[float, float, float] | None:
    """Box + depth -> a point on the surface under the box centre (median height of the
    box's points near the centre)."""
    centre = box_centre_point(K, X_WC, depth, box)
    if centre is None:
        return None
    u1, v1, u2, v2 = box_to_pixels(box, K.width, K.height)
    pts = backproject_image(K, X_WC, depth, u1, v1, u2, v2)
    near = pts[np.linalg.norm(pts[:, :2] - centre[:2], axis=1) < 0.08]
    z = float(np.median(near[:, 2])) if len(near) else float(centre[2])
    return (float(centre[0]), float(centre[1]), z)


def head_look_at(p_WBase: np.ndarray, yaw: float, torso: float, target_W) -> tuple[float, float]:
    """Approximate head (pan, tilt) that points the head camera at a world point, from the
    base pose (x, y, yaw) and torso height, using the Fetch head geometry (pan axis at
    (0.0531 - 0.0869, 0) in the base, tilt axis 0.058 above the pan link, camera 0.1425 +
    0.055 ahead of the pan axis). Positive tilt looks down."""
    c, s = math.cos(yaw), math.sin(yaw)
    d = np.asarray(target_W[:2], dtype=float) - np.asarray(p_WBase[:2], dtype=float)
    local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
    pan_x = -0.0869 + 0.0531
    rel = local - (pan_x, 0.0)
    pan = math.atan2(rel[1], rel[0])
    horizontal = max(1e-3, math.hypot(rel[0], rel[1]) - 0.1425)
    head_z = 0.3774 + torso + 0.603 + 0.058 + 0.0225
    tilt = math.atan2(head_z - float(target_W[2]), horizontal)
    return float(np.clip(pan, -1.5, 1.5)), float(np.clip(tilt, -0.7, 1.4))
