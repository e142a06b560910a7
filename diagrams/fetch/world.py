"""A generated Fetch home (scenarios/fetch/homes.py) as plant geometry: walls and furniture as
welded boxes (one body per piece, so the label image tells them apart), objects as free
bodies (the target rigid-hydroelastic against the compliant finger pads, the others point
contact), and their initial poses.
"""


import numpy as np
from pydrake.geometry import (
    AddContactMaterial,
    AddRigidHydroelasticProperties,
    Box,
    Cylinder,
    HalfSpace,
    ProximityProperties,
    Sphere,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import CoulombFriction
from pydrake.multibody.tree import SpatialInertia, UnitInertia

from scenarios.fetch.homes import WALL_HEIGHT, Furniture, Home, PlacedObject

# ----------------------------------------------------------------------------------------------
FURNITURE_FRICTION = CoulombFriction(0.8, 0.8)



OBJECT_FRICTION = CoulombFriction(1.0, 1.0)



def _rigid_props(friction=FURNITURE_FRICTION) -> ProximityProperties:
    props = ProximityProperties()
    AddContactMaterial(dissipation=5.0, friction=friction, properties=props)
    AddRigidHydroelasticProperties(resolution_hint=0.1, properties=props)
    return props



def _furniture_parts(f: Furniture) -> list[tuple[tuple[float, float, float], tuple[float, float, float], tuple]]:
    """Boxes (centre in F, size, rgb) that make a piece of furniture."""
    d, w, h = f.depth, f.width, f.height
    c = f.color
    dark = tuple(0.7 * v for v in c)
    top = 0.04
    if f.kind in ("kitchen table", "dining table", "coffee table", "desk"):
        legs = [((sx * (d / 2 - 0.05), sy * (w / 2 - 0.05), (h - top) / 2), (0.05, 0.05, h - top), dark)
                for sx in (-1, 1) for sy in (-1, 1)]
        return [((0, 0, h - top / 2), (d, w, top), c)] + legs
    if f.kind == "sofa":
        back = 0.22
        return [((0, 0, h / 2), (d, w, h), c),
                ((-d / 2 + back / 2, 0, 0.85 / 2 + h / 2), (back, w, 0.85 - h), dark),
                ((0, w / 2 - 0.08, h + 0.1), (d, 0.16, 0.2), dark),
                ((0, -w / 2 + 0.08, h + 0.1), (d, 0.16, 0.2), dark)]
    if f.kind == "bed":
        return [((0, 0, h / 2), (d, w, h), c),
                ((0, w / 2 - 0.04, 0.45), (d, 0.08, 0.9), (0.45, 0.3, 0.2))]
    if f.kind == "shelf":
        return [((0, 0, h / 2), (d, w, h), c)] + [
            ((d / 2 - 0.005, 0, z), (0.012, w * 0.95, 0.02), dark) for z in (0.28, 0.56)]
    return [((0, 0, h - top / 2), (d, w, top), dark), ((0, 0, (h - top) / 2), (d * 0.98, w * 0.98, h - top), c)]



def add_home(plant, home: Home, *, collision: bool = True) -> dict[str, object]:
    """Floor, walls and furniture (welded bodies); returns {furniture name: body}. Without
    `collision` only the visual geometry (a render-only world)."""
    world = plant.world_body()
    props = _rigid_props()
    if collision:
        plant.RegisterCollisionGeometry(world, RigidTransform(), HalfSpace(), "floor", props)
    x0, y0, x1, y1 = home.bounds
    plant.RegisterVisualGeometry(world, RigidTransform([(x0 + x1) / 2, (y0 + y1) / 2, -0.01]),
                                 Box(x1 - x0 + 2, y1 - y0 + 2, 0.02), "ground_visual", [0.35, 0.35, 0.33, 1])
    instance = plant.AddModelInstance("home")
    for r in home.rooms:
        rx0, ry0, rx1, ry1 = r.bounds
        plant.RegisterVisualGeometry(world, RigidTransform([(rx0 + rx1) / 2, (ry0 + ry1) / 2, 0.0005]),
                                     Box(rx1 - rx0, ry1 - ry0, 0.001), f"floor_{r.name}", [*r.floor_color, 1])
    walls = plant.AddRigidBody("walls", instance, SpatialInertia.Zero())
    plant.WeldFrames(plant.world_frame(), walls.body_frame())
    for k, (cx, cy, sx, sy) in enumerate(home.walls):
        X = RigidTransform([cx, cy, WALL_HEIGHT / 2])
        if collision:
            plant.RegisterCollisionGeometry(walls, X, Box(sx, sy, WALL_HEIGHT), f"wall_{k}", props)
        plant.RegisterVisualGeometry(walls, X, Box(sx, sy, WALL_HEIGHT), f"wall_{k}", [0.92, 0.91, 0.88, 1])
    bodies = {}
    for f in home.furniture:
        body = plant.AddRigidBody(f.name, instance, SpatialInertia.Zero())
        plant.WeldFrames(plant.world_frame(), body.body_frame(),
                         RigidTransform(RollPitchYaw(0, 0, f.yaw), [f.x, f.y, 0.0]))
        for k, (p, size, rgb) in enumerate(_furniture_parts(f)):
            X = RigidTransform(list(p))
            if collision:
                plant.RegisterCollisionGeometry(body, X, Box(*size), f"{f.name}_{k}", props)
            plant.RegisterVisualGeometry(body, X, Box(*size), f"{f.name}_{k}", [*rgb, 1])
        bodies[f.name] = body
    return bodies



def object_shape(o: PlacedObject):
    if o.shape == "cylinder":
        return Cylinder(o.size[0], o.size[1])
    if o.shape == "box":
        return Box(*o.size)
    return Sphere(o.size[0])



# Feet of a flat-bottomed target: sphere radius [m] (at most a quarter of the footprint's
# half-size) and how far their bottoms reach below the object's [m].
FOOT_RADIUS = 0.005
FOOT_DROP = 0.001


def feet(o: PlacedObject) -> tuple[float, list[np.ndarray]]:
    """(radius, centres in the body frame) of the point-contact feet of a flat-bottomed
    object: four spheres inside its footprint (a cylinder's rim at 45 deg, a box's
    corners), their bottoms FOOT_DROP below its bottom. A sphere needs none (no feet)."""
    if o.shape == "sphere":
        return FOOT_RADIUS, []
    if o.shape == "cylinder":
        r, h = o.size[0], o.size[1]
        radius = min(FOOT_RADIUS, r / 4)
        a = (r - radius) / np.sqrt(2)
        xy = [(sx * a, sy * a) for sx in (-1, 1) for sy in (-1, 1)]
    else:
        hx, hy, h = o.size[0] / 2, o.size[1] / 2, o.size[2]
        radius = min(FOOT_RADIUS, hx / 4, hy / 4)
        xy = [(sx * (hx - radius), sy * (hy - radius)) for sx in (-1, 1) for sy in (-1, 1)]
    z = -h / 2 + radius - FOOT_DROP
    return radius, [np.array([x, y, z]) for x, y in xy]


def add_objects(plant, objects, *, hydroelastic: set[str] = frozenset(), collision: bool = True) -> dict[str, object]:
    """Free bodies for the pickable objects; returns {body name: body} (without `collision`,
    only their visual geometry).

    Objects named in `hydroelastic` (the task's target) get rigid-hydroelastic contact: a
    contact patch against the fingers' compliant pads. Against the rigid furniture that
    falls back to point contact, one point, on which a flat-bottomed object rocks (a
    cylinder at rest crept at ~3 cm/s), so such a target also stands on four small
    point-contact feet (`feet`, collision only, 1 mm below its bottom). The others use point
    contact, which costs about a fifth as much per resting object. A rigid target is also
    cheaper than a compliant one (two tetrahedral meshes intersected at every step while
    held, the target's patch on the furniture computed at every step at rest): the expert's
    episodes ran 1.29-1.37x faster in CPU time at 5 ms (median paired ratio over six test
    seeds, two rounds, paired hand runs)."""
    instance = plant.AddModelInstance("objects")
    bodies = {}
    for o in objects:
        shape = object_shape(o)
        if o.shape == "cylinder":
            G = UnitInertia.SolidCylinder(o.size[0], o.size[1], [0, 0, 1])
        elif o.shape == "box":
            G = UnitInertia.SolidBox(*o.size)
        else:
            G = UnitInertia.SolidSphere(o.size[0])
        body = plant.AddRigidBody(o.body, instance, SpatialInertia(o.mass, np.zeros(3), G))
        props = ProximityProperties()
        AddContactMaterial(dissipation=5.0, friction=OBJECT_FRICTION, properties=props)
        if o.body in hydroelastic:
            AddRigidHydroelasticProperties(resolution_hint=0.02, properties=props)
        if collision:
            plant.RegisterCollisionGeometry(body, RigidTransform(), shape, o.body, props)
            if o.body in hydroelastic:
                foot = ProximityProperties()
                AddContactMaterial(dissipation=5.0, friction=OBJECT_FRICTION, properties=foot)
                radius, centres = feet(o)
                for k, p_BF in enumerate(centres):
                    plant.RegisterCollisionGeometry(body, RigidTransform(p_BF), Sphere(radius),
                                                    f"{o.body}_foot_{k}", foot)
        plant.RegisterVisualGeometry(body, RigidTransform(), shape, o.body, [*o.rgb, 1])
        bodies[o.body] = body
    return bodies



def object_initial_pose(o: PlacedObject, surface_z: float) -> RigidTransform:
    return RigidTransform(RollPitchYaw(0, 0, o.yaw), [o.x, o.y, surface_z + o.height / 2 + 0.001])
