"""Camera geometry for the Fetch skills (plain numpy): pinhole projection/backprojection in
Drake's camera convention (frame C: +x right, +y down, +z forward), box-to-3D grounding for
nav / pick / place, and head look-at angles.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vlm.owmm_schema import box_to_pixels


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
    vv, uu = np.mgrid[v1:v2, u1:u2]
    ok = np.isfinite(d) & (d > 0.05) & (d < 20.0)
    d, uu, vv = d[ok], uu[ok], vv[ok]
    p_C = np.stack([(uu - K.cx) / K.fx * d, (vv - K.cy) / K.fy * d, d], axis=1)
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


def estimate_grasp(K: Intrinsics, X_WC: np.ndarray, depth: np.ndarray, box, *,
                   neighbourhood: float = 0.15, grasp_depth: float = 0.035,
                   min_clearance: float = 0.025) -> GraspEstimate | None:
    """Box + depth -> a top-down grasp point.

    Backprojects the box, keeps points within `neighbourhood` of the box-centre point, takes
    the object top as the high percentile of their heights and the surface as the most
    populated height level below it,
    the grasp xy as the centroid of the top face (points within 1.5 cm of the top), and the
    grasp height `grasp_depth` below the top but at least `min_clearance` above the surface.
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
    surface = _surface_height(z, top)
    if top - surface < 0.02:
        return None  # nothing stands out of the surface here
    top_pts = near[z > top - 0.015]
    xy = top_pts[:, :2].mean(axis=0)
    gz = max(top - grasp_depth, surface + min_clearance)
    return GraspEstimate(p_WG=(float(xy[0]), float(xy[1]), gz), surface_z=surface, top_z=top)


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
