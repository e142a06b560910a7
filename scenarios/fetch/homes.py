"""Seeded homes and pick-and-place episodes for the Fetch station (plain Python, no Drake).

A home is a row or an L of 3-4 rooms (kitchen, living room, bedroom, dining room) with
1.2 m doorways (DOOR_WIDTH), furniture built from boxes (tables, counters, shelves, sofa, bed, cabinets,
...), each receptacle with a placement surface, and an occupancy grid. An episode picks a
target object on one receptacle, a goal receptacle, distractors, a start pose and one of the
paraphrased instructions "Move {object} from the {receptacle} to the {goal}".

Everything random takes the seed: `make_episode(seed)` is a pure function of it.
Splits: seeds are disjoint ranges (`split_seeds`), so validation/test homes are never seen in
training, and `test_unseen`'s targets are (category, colour) combinations no training
episode contains (scenarios/fetch/splits.py).

Frames: world W has z up, floor at z = 0. A furniture frame F has its origin at the footprint
centre on the floor, +x_F pointing to the accessible ("front") side; `depth` is along x_F,
`width` along y_F. Objects stand in the strip near the front edge so the arm reaches them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scenarios.fetch import splits
from scenarios.fetch.connectivity import free_components

# ----------------------------------------------------------------------------------------------
# Constants of the generator (documented here, not scattered).
WALL_THICKNESS = 0.10  # [m]
WALL_HEIGHT = 1.8  # [m]; low enough for the overview camera to look in.
DOOR_WIDTH = 1.2  # [m]
GRID_RES = 0.05  # occupancy cell size [m]
ROBOT_RADIUS = 0.32  # footprint radius used to inflate obstacles [m] (base 0.28, arm in CARRY 0.40).
INFLATION_MARGIN = 0.08  # extra clearance [m]
ACCESS_DEPTH = 0.85  # free strip in front of a receptacle, so the robot can stand there [m]
FRONT_STRIP = (0.08, 0.18)  # objects stand this far behind the front edge [m]
SPLIT_BASE, SPLIT_SIZE, split_seeds = splits.SPLIT_BASE, splits.SPLIT_SIZE, splits.split_seeds  # re-exported

COLORS = {
    "red": (0.85, 0.12, 0.10), "green": (0.15, 0.65, 0.20), "blue": (0.12, 0.30, 0.85),
    "yellow": (0.95, 0.85, 0.10), "orange": (0.98, 0.55, 0.08), "purple": (0.55, 0.20, 0.70),
    "white": (0.95, 0.95, 0.95), "black": (0.08, 0.08, 0.08), "pink": (0.98, 0.50, 0.70),
    "brown": (0.50, 0.30, 0.12), "gray": (0.55, 0.55, 0.55), "cyan": (0.10, 0.80, 0.85),
}


@dataclass(frozen=True, kw_only=True)
class ObjectCategory:
    # Category name as used in instructions, e.g. "mug".
    name: str
    # "cylinder", "box" or "sphere".
    shape: str
    # Nominal size [m]: cylinder (radius, height); box (x, y, z); sphere (radius,).
    size: tuple[float, ...]
    # Nominal mass [kg].
    mass: float


# 24 pickable categories. Horizontal extents stay below the 0.10 m finger opening even along a
# box's diagonal; heights >= 0.05 m so a top-down grasp clears the surface.
CATEGORIES: tuple[ObjectCategory, ...] = (
    ObjectCategory(name="mug", shape="cylinder", size=(0.040, 0.095), mass=0.25),
    ObjectCategory(name="cup", shape="cylinder", size=(0.035, 0.100), mass=0.12),
    ObjectCategory(name="can", shape="cylinder", size=(0.033, 0.120), mass=0.30),
    ObjectCategory(name="bottle", shape="cylinder", size=(0.034, 0.190), mass=0.30),
    ObjectCategory(name="jar", shape="cylinder", size=(0.042, 0.120), mass=0.30),
    ObjectCategory(name="vase", shape="cylinder", size=(0.040, 0.170), mass=0.35),
    ObjectCategory(name="candle", shape="cylinder", size=(0.030, 0.100), mass=0.15),
    ObjectCategory(name="bowl", shape="cylinder", size=(0.043, 0.060), mass=0.15),
    ObjectCategory(name="tin", shape="cylinder", size=(0.042, 0.070), mass=0.20),
    ObjectCategory(name="thermos", shape="cylinder", size=(0.035, 0.200), mass=0.35),
    ObjectCategory(name="cereal box", shape="box", size=(0.060, 0.045, 0.180), mass=0.25),
    ObjectCategory(name="tissue box", shape="box", size=(0.065, 0.065, 0.100), mass=0.12),
    ObjectCategory(name="juice box", shape="box", size=(0.050, 0.040, 0.110), mass=0.20),
    ObjectCategory(name="soap bar", shape="box", size=(0.065, 0.045, 0.050), mass=0.12),
    ObjectCategory(name="sponge", shape="box", size=(0.065, 0.040, 0.055), mass=0.05),
    ObjectCategory(name="toy block", shape="box", size=(0.055, 0.055, 0.055), mass=0.10),
    ObjectCategory(name="remote", shape="box", size=(0.060, 0.035, 0.050), mass=0.15),
    ObjectCategory(name="milk carton", shape="box", size=(0.060, 0.060, 0.160), mass=0.30),
    ObjectCategory(name="ball", shape="sphere", size=(0.042,), mass=0.15),
    ObjectCategory(name="apple", shape="sphere", size=(0.040,), mass=0.18),
    ObjectCategory(name="orange", shape="sphere", size=(0.040,), mass=0.18),
    ObjectCategory(name="lemon", shape="sphere", size=(0.034,), mass=0.10),
    ObjectCategory(name="tennis ball", shape="sphere", size=(0.034,), mass=0.06),
    ObjectCategory(name="peach", shape="sphere", size=(0.037,), mass=0.15),
)


@dataclass(frozen=True, kw_only=True)
class FurnitureKind:
    # Kind name, e.g. "counter".
    name: str
    # Depth range (along the front axis) [m].
    depth: tuple[float, float]
    # Width range (along the wall) [m].
    width: tuple[float, float]
    # Height of the placement surface [m].
    height: tuple[float, float]
    # True: back against a wall; False: free-standing.
    against_wall: bool
    # Base RGB, varied per home.
    color: tuple[float, float, float]


# name, depth, width, height [m] (ranges), against a wall, base colour: one kind per row.
KINDS = {k.name: k for k in (FurnitureKind(name=n, depth=d, width=w, height=h, against_wall=a, color=c)
                             for n, d, w, h, a, c in (
    ("counter", (0.60, 0.65), (1.6, 2.2), (0.86, 0.90), True, (0.80, 0.78, 0.72)),
    ("kitchen table", (0.75, 0.85), (1.1, 1.4), (0.72, 0.76), False, (0.62, 0.45, 0.28)),
    ("dining table", (0.85, 0.95), (1.4, 1.7), (0.72, 0.76), False, (0.45, 0.30, 0.18)),
    ("cabinet", (0.45, 0.50), (0.8, 1.2), (0.78, 0.84), True, (0.88, 0.88, 0.85)),
    ("shelf", (0.38, 0.42), (0.8, 1.1), (0.80, 0.86), True, (0.55, 0.38, 0.22)),
    ("sofa", (0.85, 0.95), (1.8, 2.2), (0.44, 0.46), True, (0.30, 0.35, 0.55)),
    ("coffee table", (0.55, 0.65), (0.9, 1.1), (0.44, 0.48), False, (0.35, 0.25, 0.18)),
    ("tv stand", (0.42, 0.48), (1.2, 1.6), (0.50, 0.55), True, (0.20, 0.20, 0.22)),
    ("bed", (1.40, 1.60), (1.9, 2.1), (0.52, 0.56), True, (0.85, 0.85, 0.95)),
    ("nightstand", (0.40, 0.45), (0.45, 0.55), (0.55, 0.60), True, (0.60, 0.42, 0.25)),
    ("desk", (0.60, 0.70), (1.1, 1.4), (0.73, 0.76), True, (0.70, 0.60, 0.45)),
))}

ROOM_FURNITURE = {
    "kitchen": ("counter", "kitchen table", "cabinet"),
    "living room": ("sofa", "coffee table", "shelf", "tv stand"),
    "bedroom": ("bed", "nightstand", "desk"),
    "dining room": ("dining table", "cabinet", "shelf"),
}

INSTRUCTION_TEMPLATES = (
    "Move the {object} from the {receptacle} to the {goal}.",
    "Take the {object} from the {receptacle} and put it on the {goal}.",
    "Could you bring the {object} on the {receptacle} over to the {goal}?",
    "Pick up the {object} from the {receptacle} and place it on the {goal}.",
    "Please carry the {object} from the {receptacle} to the {goal}.",
    "The {object} on the {receptacle} belongs on the {goal}; move it there.",
    "Relocate the {object} that is on the {receptacle} to the {goal}.",
    "Go get the {object} from the {receptacle} and leave it on the {goal}.",
    "I'd like the {object} moved from the {receptacle} onto the {goal}.",
    "Grab the {object} off the {receptacle} and set it down on the {goal}.",
)


@dataclass(frozen=True, kw_only=True)
class Room:
    # Room name, e.g. "kitchen".
    name: str
    # Axis-aligned floor rectangle (xmin, ymin, xmax, ymax) inside the walls [m].
    bounds: tuple[float, float, float, float]
    # Floor RGB.
    floor_color: tuple[float, float, float]


@dataclass(frozen=True, kw_only=True)
class Furniture:
    # Unique name used in instructions, e.g. "kitchen counter".
    name: str
    # Kind, a key of KINDS.
    kind: str
    # Room name.
    room: str
    # Footprint centre (x, y) in W and yaw of +x_F (the accessible side) [m, rad].
    x: float
    y: float
    yaw: float
    # Footprint depth (along x_F) and width (along y_F), and placement-surface height [m].
    depth: float
    width: float
    height: float
    # RGB.
    color: tuple[float, float, float]

    def to_world(self, p_F) -> np.ndarray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([self.x + c * p_F[0] - s * p_F[1], self.y + s * p_F[0] + c * p_F[1]])

    def to_local(self, p_W) -> np.ndarray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        d = np.asarray(p_W[:2], dtype=float) - (self.x, self.y)
        return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])

    def surface_extent(self) -> tuple[float, float, float, float]:
        """Placement rectangle in F (xmin, ymin, xmax, ymax); the sofa's is its seat."""
        if self.kind == "sofa":
            return (-self.depth / 2 + 0.25, -self.width / 2 + 0.15, self.depth / 2, self.width / 2 - 0.15)
        return (-self.depth / 2, -self.width / 2, self.depth / 2, self.width / 2)

    def on_surface(self, p_W, margin: float = 0.0) -> bool:
        u = self.to_local(p_W)
        x0, y0, x1, y1 = self.surface_extent()
        return x0 - margin <= u[0] <= x1 + margin and y0 - margin <= u[1] <= y1 + margin

    def corners(self, pad: float = 0.0) -> np.ndarray:
        d, w = self.depth / 2 + pad, self.width / 2 + pad
        return np.array([self.to_world(p) for p in ((d, w), (-d, w), (-d, -w), (d, -w))])


@dataclass(frozen=True, kw_only=True)
class PlacedObject:
    # Unique body name in the plant, e.g. "object_3".
    body: str
    # Instruction name, e.g. "red mug" (unique in its home).
    name: str
    # Category name.
    category: str
    # "cylinder", "box", "sphere" and the scaled size [m] (see ObjectCategory.size).
    shape: str
    size: tuple[float, ...]
    mass: float
    rgb: tuple[float, float, float]
    # Furniture the object stands on, and its initial pose: (x, y) [m], yaw [rad].
    receptacle: str
    x: float
    y: float
    yaw: float

    @property
    def height(self) -> float:
        return {"cylinder": self.size[-1], "box": self.size[-1], "sphere": 2 * self.size[0]}[self.shape]


@dataclass(frozen=True, kw_only=True)
class Home:
    seed: int
    rooms: tuple[Room, ...]
    # Wall boxes: (cx, cy, sx, sy) [m] (axis aligned, full height WALL_HEIGHT).
    walls: tuple[tuple[float, float, float, float], ...]
    furniture: tuple[Furniture, ...]
    # House outer bounds (xmin, ymin, xmax, ymax) [m].
    bounds: tuple[float, float, float, float]

    def furniture_named(self, name: str) -> Furniture:
        for f in self.furniture:
            if f.name == name:
                return f
        raise KeyError(name)


@dataclass(frozen=True, kw_only=True)
class Episode:
    seed: int
    home: Home
    objects: tuple[PlacedObject, ...]
    # Body name of the object to move, its start receptacle and the goal receptacle.
    target: str
    start_receptacle: str
    goal_receptacle: str
    instruction: str
    # Robot start pose (x, y, yaw) [m, rad].
    start_pose: tuple[float, float, float]

    def object_named(self, body: str) -> PlacedObject:
        return next(o for o in self.objects if o.body == body)

    @property
    def target_object(self) -> PlacedObject:
        return self.object_named(self.target)


# ----------------------------------------------------------------------------------------------
class OccupancyGrid:
    """Boolean grids over the house: `occupied` (walls + furniture footprints), `walls` only,
    and `free` (not occupied after inflating by the robot radius + margin). Cell (i, j) has
    centre (x0 + (i + 0.5) res, y0 + (j + 0.5) res)."""

    def __init__(self, *, home: Home, res: float = GRID_RES):
        x0, y0, x1, y1 = home.bounds
        self.res, self.x0, self.y0 = res, x0, y0
        self.nx, self.ny = int(math.ceil((x1 - x0) / res)), int(math.ceil((y1 - y0) / res))
        xs = x0 + (np.arange(self.nx) + 0.5) * res
        ys = y0 + (np.arange(self.ny) + 0.5) * res
        self.X, self.Y = np.meshgrid(xs, ys, indexing="ij")
        self.walls = np.zeros((self.nx, self.ny), dtype=bool)
        for cx, cy, sx, sy in home.walls:
            self.walls |= (np.abs(self.X - cx) <= sx / 2) & (np.abs(self.Y - cy) <= sy / 2)
        # Outside the house counts as wall.
        self.walls |= (self.X < x0 + WALL_THICKNESS) | (self.X > x1 - WALL_THICKNESS)
        self.walls |= (self.Y < y0 + WALL_THICKNESS) | (self.Y > y1 - WALL_THICKNESS)
        self.occupied = self.walls.copy()
        for f in home.furniture:
            self.occupied |= self._footprint(f, 0.0)
        r = int(math.ceil((ROBOT_RADIUS + INFLATION_MARGIN) / res))
        self.free = ~_dilate(self.occupied, r)

    def _footprint(self, f: Furniture, pad: float) -> np.ndarray:
        c, s = math.cos(f.yaw), math.sin(f.yaw)
        dx, dy = self.X - f.x, self.Y - f.y
        u, v = c * dx + s * dy, -s * dx + c * dy
        return (np.abs(u) <= f.depth / 2 + pad) & (np.abs(v) <= f.width / 2 + pad)

    def cell(self, p) -> tuple[int, int]:
        i = int(math.floor((p[0] - self.x0) / self.res))
        j = int(math.floor((p[1] - self.y0) / self.res))
        return min(max(i, 0), self.nx - 1), min(max(j, 0), self.ny - 1)

    def point(self, ij) -> np.ndarray:
        return np.array([self.x0 + (ij[0] + 0.5) * self.res, self.y0 + (ij[1] + 0.5) * self.res])

    def is_free(self, p) -> bool:
        return bool(self.free[self.cell(p)])

    def segment_clear(self, a, b, grid: np.ndarray | None = None) -> bool:
        """True if no cell of `grid` (default: not free) lies on the segment a-b."""
        bad = ~self.free if grid is None else grid
        n = max(2, int(np.linalg.norm(np.subtract(b, a)) / (0.5 * self.res)) + 1)
        # The cells of the n points a + t (b - a), t = linspace(0, 1, n): `cell` of each
        # point, vectorised (the same float operations).
        a2, b2 = np.asarray(a, dtype=float)[:2], np.asarray(b, dtype=float)[:2]
        pts = a2 + np.linspace(0.0, 1.0, n)[:, None] * (b2 - a2)
        i = np.clip(np.floor((pts[:, 0] - self.x0) / self.res).astype(int), 0, self.nx - 1)
        j = np.clip(np.floor((pts[:, 1] - self.y0) / self.res).astype(int), 0, self.ny - 1)
        return not bool(bad[i, j].any())


def _dilate(mask: np.ndarray, r: int) -> np.ndarray:
    from scipy.ndimage import binary_dilation

    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    return binary_dilation(mask, structure=(xx * xx + yy * yy) <= r * r)


# ----------------------------------------------------------------------------------------------
def _vary(rgb, rng, amount=0.08):
    return tuple(float(np.clip(c + rng.uniform(-amount, amount), 0.0, 1.0)) for c in rgb)


def _layout_rooms(rng) -> tuple[list[tuple[float, float, float, float]], list[tuple[int, int, str]]]:
    """Room rectangles (including half walls) and adjacency (a, b, "x"|"y" shared wall axis)."""
    n = int(rng.integers(3, 5))
    if n == 3:
        widths = rng.uniform(3.6, 4.8, size=3)
        depth = rng.uniform(4.0, 5.0)
        xs = np.concatenate([[0.0], np.cumsum(widths)])
        rects = [(xs[i], 0.0, xs[i + 1], depth) for i in range(3)]
        adj = [(0, 1, "x"), (1, 2, "x")]
    else:
        wx = rng.uniform(3.6, 4.8, size=2)
        wy = rng.uniform(3.8, 4.8, size=2)
        xs, ys = [0.0, wx[0], wx[0] + wx[1]], [0.0, wy[0], wy[0] + wy[1]]
        rects = [(xs[0], ys[0], xs[1], ys[1]), (xs[1], ys[0], xs[2], ys[1]),
                 (xs[0], ys[1], xs[1], ys[2]), (xs[1], ys[1], xs[2], ys[2])]
        adj = [(0, 1, "x"), (2, 3, "x"), (0, 2, "y"), (1, 3, "y")]
        # Drop one internal door (the rooms stay connected through the others).
        adj.pop(int(rng.integers(0, 4)))
    return rects, adj


def _walls(rects, adj, rng, doors_out: list | None = None) -> list[tuple[float, float, float, float]]:
    """Wall boxes (cx, cy, sx, sy); appends each doorway's keep-out box (same format, 1 m deep
    on both sides) to doors_out."""
    t = WALL_THICKNESS
    doors_out = [] if doors_out is None else doors_out
    x0, y0 = min(r[0] for r in rects), min(r[1] for r in rects)
    x1, y1 = max(r[2] for r in rects), max(r[3] for r in rects)
    # Outer walls centred on the rectangles' edges, like the internal ones.
    walls = [((x0 + x1) / 2, y0, x1 - x0 + t, t), ((x0 + x1) / 2, y1, x1 - x0 + t, t),
             (x0, (y0 + y1) / 2, t, y1 - y0 + t), (x1, (y0 + y1) / 2, t, y1 - y0 + t)]
    doors = {(a, b) for a, b, _ in adj}
    # Every pair of rooms that shares an edge gets a wall, with a door if adjacent in `adj`.
    for a in range(len(rects)):
        for b in range(a + 1, len(rects)):
            ra, rb = rects[a], rects[b]
            if abs(ra[2] - rb[0]) < 1e-9 or abs(rb[2] - ra[0]) < 1e-9:
                xw = ra[2] if abs(ra[2] - rb[0]) < 1e-9 else ra[0]
                lo, hi = max(ra[1], rb[1]), min(ra[3], rb[3])
                if hi - lo <= 0:
                    continue
                segs = _door_split(lo, hi, (a, b) in doors, rng)
                walls += [(xw, (s0 + s1) / 2, t, s1 - s0) for s0, s1 in segs]
                if len(segs) == 2:
                    doors_out.append((xw, (segs[0][1] + segs[1][0]) / 2, 2.0, DOOR_WIDTH + 0.2))
            elif abs(ra[3] - rb[1]) < 1e-9 or abs(rb[3] - ra[1]) < 1e-9:
                yw = ra[3] if abs(ra[3] - rb[1]) < 1e-9 else ra[1]
                lo, hi = max(ra[0], rb[0]), min(ra[2], rb[2])
                if hi - lo <= 0:
                    continue
                segs = _door_split(lo, hi, (a, b) in doors, rng)
                walls += [((s0 + s1) / 2, yw, s1 - s0, t) for s0, s1 in segs]
                if len(segs) == 2:
                    doors_out.append(((segs[0][1] + segs[1][0]) / 2, yw, DOOR_WIDTH + 0.2, 2.0))
    return walls


def _door_split(lo, hi, door: bool, rng):
    if not door:
        return [(lo, hi)]
    c = rng.uniform(lo + 0.5 + DOOR_WIDTH / 2, hi - 0.5 - DOOR_WIDTH / 2)
    return [(lo, c - DOOR_WIDTH / 2), (c + DOOR_WIDTH / 2, hi)]


def _place_furniture(home_rooms, walls, rng, doors=()) -> list[Furniture] | None:
    placed: list[Furniture] = []
    names_used: dict[str, int] = {}
    wall_boxes = [(cx - sx / 2, cy - sy / 2, cx + sx / 2, cy + sy / 2) for cx, cy, sx, sy in walls]
    wall_polys = [np.array([(wb[0], wb[1]), (wb[2], wb[1]), (wb[2], wb[3]), (wb[0], wb[3])]) for wb in wall_boxes]
    door_polys = [np.array([(cx - sx / 2, cy - sy / 2), (cx + sx / 2, cy - sy / 2),
                            (cx + sx / 2, cy + sy / 2), (cx - sx / 2, cy + sy / 2)]) for cx, cy, sx, sy in doors]
    placed_polys: list[tuple[np.ndarray, np.ndarray]] = []  # (padded footprint, access strip) of each placed piece

    def footprint_poly(f: Furniture, pad=0.0):
        return f.corners(pad)

    def overlaps(f: Furniture) -> bool:
        # Footprint + access strip must not overlap other furniture (+ their access strips),
        # must stay inside the room, and the access strip must not touch walls.
        box = _rect_of(f, 0.02, 0.0)
        acc = _access_rect(f)
        x0, y0, x1, y1 = [r for r in home_rooms if r.name == f.room][0].bounds
        for poly in (_rect_of(f, 0.0, 0.0), acc):
            if poly[:, 0].min() < x0 - 1e-6 or poly[:, 0].max() > x1 + 1e-6:
                return True
            if poly[:, 1].min() < y0 - 1e-6 or poly[:, 1].max() > y1 + 1e-6:
                return True
        for gb, ga in placed_polys:
            for p in (box, acc):
                for q in (gb, ga):
                    if p is acc and q is ga:
                        continue  # access strips may overlap
                    if _polys_overlap(p, q):
                        return True
        for dpoly in door_polys:
            if _polys_overlap(box, dpoly):
                return True
        inner = _rect_of(f, -0.01, 0.0)
        for wpoly in wall_polys:
            if _polys_overlap(acc, wpoly):
                return True
            if _polys_overlap(inner, wpoly):
                return True
        return False

    for room in home_rooms:
        x0, y0, x1, y1 = room.bounds
        for kind_name in ROOM_FURNITURE[room.name]:
            kind = KINDS[kind_name]
            ok = False
            for _ in range(60):
                d = rng.uniform(*kind.depth)
                w = rng.uniform(*kind.width)
                h = rng.uniform(*kind.height)
                if kind.against_wall:
                    side = int(rng.integers(0, 4))  # which wall: 0 -x, 1 +x, 2 -y, 3 +y
                    if side in (0, 1):
                        y = rng.uniform(y0 + w / 2 + 0.1, y1 - w / 2 - 0.1)
                        x = x0 + d / 2 + 0.01 if side == 0 else x1 - d / 2 - 0.01
                        yaw = 0.0 if side == 0 else math.pi
                    else:
                        x = rng.uniform(x0 + w / 2 + 0.1, x1 - w / 2 - 0.1)
                        y = y0 + d / 2 + 0.01 if side == 2 else y1 - d / 2 - 0.01
                        yaw = math.pi / 2 if side == 2 else -math.pi / 2
                else:
                    x = rng.uniform(x0 + 1.0, x1 - 1.0)
                    y = rng.uniform(y0 + 1.0, y1 - 1.0)
                    yaw = float(rng.choice([0.0, math.pi / 2, math.pi, -math.pi / 2]))
                base = kind_name if kind_name not in ("cabinet", "shelf") else f"{room.name} {kind_name}"
                if kind_name == "counter":
                    base = "kitchen counter"
                name = base
                f = Furniture(name=name, kind=kind_name, room=room.name, x=float(x), y=float(y),
                              yaw=float(yaw), depth=float(d), width=float(w), height=float(h),
                              color=_vary(kind.color, rng))
                if not overlaps(f):
                    placed.append(f)
                    placed_polys.append((_rect_of(f, 0.05, 0.0), _access_rect(f)))
                    names_used[name] = names_used.get(name, 0) + 1
                    ok = True
                    break
            if not ok and kind_name in ROOM_FURNITURE[room.name][:1]:
                return None  # the room's main piece must fit
    return placed


def _rect_of(f: Furniture, pad: float, front_extra: float) -> np.ndarray:
    d, w = f.depth / 2 + pad, f.width / 2 + pad
    return np.array([f.to_world(p) for p in ((d + front_extra, w), (-d, w), (-d, -w), (d + front_extra, -w))])


def _access_rect(f: Furniture) -> np.ndarray:
    d, w = f.depth / 2, f.width / 2
    lo, hi = d + 0.02, d + ACCESS_DEPTH
    return np.array([f.to_world(p) for p in ((hi, w * 0.8), (lo, w * 0.8), (lo, -w * 0.8), (hi, -w * 0.8))])


def _polys_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test for two convex quadrilaterals (4x2 arrays)."""
    for poly in (a, b):
        for i in range(len(poly)):
            e = poly[(i + 1) % len(poly)] - poly[i]
            n = np.array([-e[1], e[0]])
            pa, pb = a @ n, b @ n
            if pa.max() <= pb.min() + 1e-9 or pb.max() <= pa.min() + 1e-9:
                return False
    return True


def make_home(seed: int) -> Home:
    """A home from a seed (deterministic). Retries layouts until every receptacle has a
    reachable free standing spot in front of it."""
    rng = np.random.default_rng([seed, 6])
    for _attempt in range(50):
        rects, adj = _layout_rooms(rng)
        room_names = ["kitchen", "living room", "bedroom", "dining room"][: len(rects)]
        order = rng.permutation(len(rects))
        t = WALL_THICKNESS
        rooms = tuple(
            Room(name=room_names[k], bounds=(rects[i][0] + t / 2, rects[i][1] + t / 2,
                                             rects[i][2] - t / 2, rects[i][3] - t / 2),
                 floor_color=_vary((0.78, 0.74, 0.66), rng, 0.12))
            for k, i in enumerate(order))
        doors: list = []
        walls = _walls(rects, adj, rng, doors)
        furniture = _place_furniture(rooms, walls, rng, doors)
        if furniture is None:
            continue
        bounds = (min(r[0] for r in rects) - t / 2, min(r[1] for r in rects) - t / 2,
                  max(r[2] for r in rects) + t / 2, max(r[3] for r in rects) + t / 2)
        home = Home(seed=seed, rooms=rooms, walls=tuple(tuple(float(v) for v in w) for w in walls),
                    furniture=tuple(furniture), bounds=tuple(float(b) for b in bounds))
        grid = OccupancyGrid(home=home)
        if _all_receptacles_reachable(home, grid):
            return home
    raise RuntimeError(f"could not generate a navigable home for seed {seed}")


def approach_point(f: Furniture, grid: OccupancyGrid, along: float = 0.0) -> np.ndarray | None:
    """The free cell in front of the receptacle closest to its front edge at lateral offset
    `along` (F's y), or None."""
    for dist in np.arange(0.30, ACCESS_DEPTH + 0.3, grid.res / 2):
        p = f.to_world((f.depth / 2 + dist, along))
        if grid.is_free(p):
            return p
    return None


def _all_receptacles_reachable(home: Home, grid: OccupancyGrid) -> bool:
    labels, _ = free_components(grid.free)
    comps = set()
    for f in home.furniture:
        p = approach_point(f, grid)
        if p is None:
            return False
        comps.add(int(labels[grid.cell(p)]))
    return len(comps) == 1 and 0 not in comps


def navigable_component(grid: OccupancyGrid, p) -> np.ndarray:
    """Mask of the free cells connected to point p (the base planner's steps:
    scenarios/fetch/connectivity.py)."""
    labels, _ = free_components(grid.free)
    return labels == labels[grid.cell(p)]


def _object_name(cat: ObjectCategory, color: str, scale: float) -> str:
    size = "small " if scale < 0.9 else ("large " if scale > 1.1 else "")
    return f"{size}{color} {cat.name}"


def make_episode(seed: int, *, num_objects: int | None = None) -> Episode:
    """An episode from a seed: home, objects, task, instruction, start pose (deterministic)."""
    home = make_home(seed)
    grid = OccupancyGrid(home=home)
    rng = np.random.default_rng([seed, 7])
    n = int(num_objects if num_objects is not None else rng.integers(4, 8))
    receptacles = list(home.furniture)
    idx = rng.permutation(len(receptacles))
    start_f, goal_f = receptacles[idx[0]], receptacles[idx[1]]
    objects: list[PlacedObject] = []
    used_names: set[str] = set()
    occupied_spots: dict[str, list[np.ndarray]] = {}

    policy, held_out = splits.object_policy(seed), sorted(splits.HELD_OUT)
    cat_by_name = {c.name: c for c in CATEGORIES}

    def draw_kind(is_target: bool) -> tuple[ObjectCategory, str]:
        if policy == "unseen" and is_target:
            cat_name, color = held_out[int(rng.integers(len(held_out)))]
            return cat_by_name[cat_name], color
        while True:  # "seen": redraw (from the same rng) until allowed; 7/8 pass
            cat = CATEGORIES[int(rng.integers(len(CATEGORIES)))]
            color = list(COLORS)[int(rng.integers(len(COLORS)))]
            if policy != "seen" or not splits.is_held_out(cat.name, color):
                return cat, color

    def place_on(f: Furniture, k: int) -> PlacedObject | None:
        for _ in range(40):
            cat, color = draw_kind(k == 0)
            scale = float(rng.choice([0.85, 1.0, 1.0, 1.15]))
            name = _object_name(cat, color, scale)
            same_kind = any(o.category == cat.name and name.split()[-1] == o.name.split()[-1]
                            and color in o.name for o in objects)
            if name in used_names or same_kind:
                continue
            size = tuple(s * scale for s in cat.size)
            if cat.shape == "box":
                size = tuple(min(s, 0.069) if i < 2 else s for i, s in enumerate(size))
            if cat.shape in ("cylinder", "sphere"):
                size = (min(size[0], 0.045),) + size[1:]
            # Lateral position along the front strip, away from the ends.
            x0, y0, x1, y1 = f.surface_extent()
            half = max(0.0, (y1 - y0) / 2 - 0.15)
            along = rng.uniform(-half, half) if half > 0 else 0.0
            depth_in = rng.uniform(*FRONT_STRIP)
            u = (x1 - depth_in, (y0 + y1) / 2 + along)
            p = f.to_world(u)
            if any(np.linalg.norm(p - q) < 0.2 for q in occupied_spots.get(f.name, [])):
                continue
            # Must be reachable: a free standing spot in front of it.
            if approach_point(f, grid, along=u[1]) is None:
                continue
            occupied_spots.setdefault(f.name, []).append(p)
            used_names.add(name)
            return PlacedObject(body=f"object_{k}", name=name, category=cat.name, shape=cat.shape,
                                size=tuple(float(s) for s in size), mass=cat.mass * scale ** 3,
                                rgb=COLORS[color], receptacle=f.name, x=float(p[0]), y=float(p[1]),
                                yaw=float(rng.uniform(-math.pi, math.pi)))
        return None

    target = place_on(start_f, 0)
    if target is None:
        raise RuntimeError(f"seed {seed}: could not place the target object")
    objects.append(target)
    for k in range(1, n):
        f = receptacles[int(rng.integers(len(receptacles)))]
        o = place_on(f, k)
        if o is not None:
            objects.append(o)
    # Start pose: a random free cell in the navigable component, random yaw.
    comp = navigable_component(grid, approach_point(start_f, grid))
    cells = np.argwhere(comp)
    ij = cells[int(rng.integers(len(cells)))]
    p = grid.point(ij)
    start_pose = (float(p[0]), float(p[1]), float(rng.uniform(-math.pi, math.pi)))
    template = INSTRUCTION_TEMPLATES[int(rng.integers(len(INSTRUCTION_TEMPLATES)))]
    instruction = template.format(object=target.name, receptacle=start_f.name, goal=goal_f.name)
    return Episode(seed=seed, home=home, objects=tuple(objects), target=target.body,
                   start_receptacle=start_f.name, goal_receptacle=goal_f.name,
                   instruction=instruction, start_pose=start_pose)


def choose_place_spot(episode: Episode, grid: OccupancyGrid) -> tuple[float, float, float]:
    """A free spot (x, y, z) on the goal receptacle's front strip: at least 0.18 m from every
    object and with a free standing spot in front (deterministic in the episode seed)."""
    f = episode.home.furniture_named(episode.goal_receptacle)
    rng = np.random.default_rng([episode.seed, 8])
    x0, y0, x1, y1 = f.surface_extent()
    half = max(0.0, (y1 - y0) / 2 - 0.15)
    depth_in = 0.5 * (FRONT_STRIP[0] + FRONT_STRIP[1])
    best = None
    for _ in range(200):
        along = rng.uniform(-half, half) if half > 0 else 0.0
        u = (x1 - depth_in, (y0 + y1) / 2 + along)
        p = f.to_world(u)
        clearance = min((math.hypot(p[0] - o.x, p[1] - o.y) for o in episode.objects), default=9.0)
        if approach_point(f, grid, along=u[1]) is None:
            continue
        if clearance >= 0.18:
            return (float(p[0]), float(p[1]), float(f.height))
        if best is None or clearance > best[0]:
            best = (clearance, p)
    if best is None:
        p = f.to_world((x1 - depth_in, (y0 + y1) / 2))
        return (float(p[0]), float(p[1]), float(f.height))
    return (float(best[1][0]), float(best[1][1]), float(f.height))


def single_table_episode(*, object_shape: str = "cylinder", object_xy=(2.72, 2.5), start_pose=(2.17, 2.5, 0.0),
                         table_height: float = 0.75) -> Episode:
    """A minimal scene for skill tests: one 6 x 5 m room, one table (front facing -x, edge at
    x = 2.6), one object on it, the robot in front of the table."""
    room = Room(name="kitchen", bounds=(0.05, 0.05, 5.95, 4.95), floor_color=(0.8, 0.78, 0.7))
    table = Furniture(name="kitchen table", kind="kitchen table", room="kitchen", x=3.0, y=2.5, yaw=math.pi,
                      depth=0.8, width=1.2, height=table_height, color=(0.6, 0.4, 0.3))
    shelf = Furniture(name="kitchen shelf", kind="shelf", room="kitchen", x=0.3, y=2.5, yaw=0.0,
                      depth=0.4, width=1.0, height=0.82, color=(0.55, 0.38, 0.22))
    home = Home(seed=0, rooms=(room,), furniture=(table, shelf), bounds=(-0.05, -0.05, 6.05, 5.05),
                walls=((3.0, 0.0, 6.1, 0.1), (3.0, 5.0, 6.1, 0.1), (0.0, 2.5, 0.1, 5.1), (6.0, 2.5, 0.1, 5.1)))
    size = {"cylinder": (0.04, 0.095), "box": (0.055, 0.045, 0.08), "sphere": (0.04,)}[object_shape]
    obj = PlacedObject(body="object_0", name="red mug", category="mug", shape=object_shape, size=size, mass=0.2,
                       rgb=(0.9, 0.1, 0.1), receptacle="kitchen table", x=float(object_xy[0]), y=float(object_xy[1]),
                       yaw=0.3)
    return Episode(seed=0, home=home, objects=(obj,), target="object_0", start_receptacle="kitchen table",
                   goal_receptacle="kitchen shelf",
                   instruction="Move the red mug from the kitchen table to the kitchen shelf.",
                   start_pose=tuple(float(v) for v in start_pose))


def scenario_episode(scenario, seed: int) -> "Episode":
    """The episode a Fetch scenario (its `layout`, `num_objects`) runs for `seed`; a seed no
    home can be generated for is a one-line UserError."""
    from common.errors import UserError

    if scenario.layout == "single_table":
        return single_table_episode()
    try:
        return make_episode(seed, num_objects=None if scenario.num_objects < 0 else scenario.num_objects)
    except RuntimeError as e:
        raise UserError(f"seed {seed}: {e}") from None

