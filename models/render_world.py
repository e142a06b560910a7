"""The render-only world: a MultibodyPlant that is never simulated, registered with its own
SceneGraph ("render_scene_graph") that holds the VTK renderers, its geometry posed by a
MultibodyPositionToGeometryPose ("render_poses") from a [q; v] of the plant's layout.

The G1 and Fetch stations (diagrams/g1/station.py, diagrams/fetch/station.py) feed it the
simulation plant's state (`connect_to_plant`): SceneGraph updates the poses in every render
engine it holds whenever any geometry query is made, so a renderer in the simulation's
SceneGraph would cost a VTK pose update of every visual at every contact query, although
the cameras render far less often; here the render chain is evaluated only when a camera
renders. The VLM's scene renderer (vlm/g1/render.py) and the Fetch render world feed it a
state they pose themselves.

The render world has no proximity geometry (nothing queries contact in it): the builder
removes the proximity role of whatever the models registered.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, TypeVar

from pydrake.geometry import MakeRenderEngineVtk, RenderEngineVtkParams, Role, SceneGraph
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.rendering import MultibodyPositionToGeometryPose

T = TypeVar("T")


@dataclass(frozen=True, kw_only=True)
class RenderWorld:
    """What add_render_world added to the builder."""

    # The render plant (continuous, finalized; not a system of the diagram, never simulated).
    plant: MultibodyPlant
    # SceneGraph "render_scene_graph", which holds the renderers.
    scene_graph: SceneGraph
    # MultibodyPositionToGeometryPose "render_poses": its input, [q; v] of `plant`, poses
    # the render SceneGraph.
    poses: MultibodyPositionToGeometryPose


def add_render_world(builder, add_models: Callable[[MultibodyPlant, SceneGraph], T], *,
                     renderers: dict[str, RenderEngineVtkParams] | None = None) -> tuple[RenderWorld, T]:
    """Adds the render-only world to `builder`: `add_models(plant, scene_graph)` registers
    the models in the render plant (before Finalize; its result is returned beside the
    world), then each of `renderers` (name -> VTK parameters) is added to the render
    SceneGraph. The poses' input is left unconnected (connect_to_plant, or export it)."""
    plant = MultibodyPlant(0.0)
    scene_graph = builder.AddNamedSystem("render_scene_graph", SceneGraph())
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    models = add_models(plant, scene_graph)
    plant.Finalize()
    source = plant.get_source_id()
    for g in scene_graph.model_inspector().GetAllGeometryIds(Role.kProximity):
        scene_graph.RemoveRole(source, g, Role.kProximity)
    for name, params in (renderers or {}).items():
        scene_graph.AddRenderer(name, MakeRenderEngineVtk(params))
    poses = builder.AddNamedSystem("render_poses", MultibodyPositionToGeometryPose(
        plant, input_multibody_state=True))
    builder.Connect(poses.get_output_port(), scene_graph.get_source_pose_port(source))
    return RenderWorld(plant=plant, scene_graph=scene_graph, poses=poses), models


def body_names(plant) -> list[tuple[str, str]]:
    """(model instance, body) names in body-index order: what the render labels (body
    indices) mean."""
    bodies = [plant.get_body(BodyIndex(i)) for i in range(plant.num_bodies())]
    return [(plant.GetModelInstanceName(b.model_instance()), b.name()) for b in bodies]


def connect_to_plant(builder, world: RenderWorld, plant: MultibodyPlant) -> None:
    """Poses the render world from the simulation plant's state, after checking that both
    plants have the same state layout and the same bodies in the same order (so the same
    render labels, which are body indices)."""
    if world.plant.GetPositionNames() != plant.GetPositionNames():
        raise RuntimeError("the render plant's positions differ from the simulation plant's")
    if body_names(world.plant) != body_names(plant):
        raise RuntimeError("the render plant's bodies (render labels) differ from the simulation plant's")
    builder.Connect(plant.get_state_output_port(), world.poses.get_input_port())
