"""The controller's own collision scene (Section IV) and the station's obstacle geometry.

The controller evaluates its constraint forces on its *own* model, in the robot base frame B
(the mounting ``X_WB`` is calibrated, unlike the camera): a MultibodyPlant with the TX90's
collision geometry (one capsule or cylinder per link, from the URDF), the table and the
obstacles as anchored geometry, and a SceneGraph to query signed distances. World-frame
scenario objects are converted to B by :func:`obstacles_in_base` and :func:`table_in_base`.

Collision filtering (both here and, as skipped pairs, in the true-world monitor):

- bodies joined by a joint, or welded together, are filtered by MultibodyPlant itself
  (base_link is welded to the world, so base_link vs the table/obstacles is filtered too);
- :data:`SELF_COLLISION_EXCLUDED_PAIRS`: pairs whose geometries are always near (or
  overlap) by construction, measured over 3000 random poses within the joint limits
  (``tests/systems/test_constraint_forces.py`` repeats the check): the wrist group
  link_4 / link_5 / link_6 / ee_marker among itself (-49 to +135 mm), the forearm capsule
  running alongside the upper arm's (link_2, link_4: -3 to +20 mm), and the upper arm's
  shoulder end above the base (base_link, link_2: 25 to 117 mm). A 0.1 m distance force
  on them would act almost everywhere; their motion is bounded by the joint limits (and
  the joint-limit barrier) instead;
- :data:`TABLE_EXCLUDED_BODIES` vs the table: the base stands on it.

The station calls :func:`add_obstacles` to register the same obstacles in the true world.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from pydrake.geometry import (
    Box,
    CollisionFilterDeclaration,
    Cylinder,
    GeometrySet,
    Shape,
    Sphere,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, CoulombFriction
from pydrake.multibody.tree import FixedOffsetFrame
from pydrake.systems.framework import DiagramBuilder

from stereo_vs.robot import tx90

#: Name prefix of obstacle geometry (controller scene and station alike).
OBSTACLE_PREFIX = "obstacle::"
#: Name of the controller scene's table geometry.
TABLE_NAME = "table"
#: The controller's table box reaches at least this far below its top face [m], so a link
#: pushed below the top still finds the top as the nearest face (a thin box would flip the
#: separating direction once a capsule penetrates more than its thickness).
TABLE_MIN_DEPTH_M = 0.5

_WRIST = ("link_4", "link_5", "link_6", "ee_marker")
#: Body-name pairs never checked for self-collision (module docstring).
SELF_COLLISION_EXCLUDED_PAIRS: frozenset[frozenset[str]] = frozenset(
    {frozenset((a, b)) for i, a in enumerate(_WRIST) for b in _WRIST[i + 1:]}
    | {frozenset(("link_2", "link_4")), frozenset(("base_link", "link_2"))}
)
#: Bodies never checked against the table.
TABLE_EXCLUDED_BODIES: tuple[str, ...] = ("base_link", "link_1")

_OBSTACLE_RGBA = np.array([0.3, 0.4, 0.8, 0.8])


@dataclasses.dataclass(frozen=True)
class SceneObstacle:
    """An anchored shape ``shape`` at pose ``X_BO`` in the base frame B."""

    name: str
    shape: Shape
    X_BO: RigidTransform


def obstacle_shape(obstacle) -> Shape:
    """The Drake shape of a :class:`~stereo_vs.scenario.ObstacleConfig` (size as documented
    there: box edges, sphere radius, cylinder radius and length along z) [m]."""
    size = [float(v) for v in obstacle.size]
    if obstacle.shape == "box":
        return Box(*size)
    if obstacle.shape == "sphere":
        return Sphere(size[0])
    if obstacle.shape == "cylinder":
        return Cylinder(size[0], size[1])
    raise ValueError(f"obstacle {obstacle.name!r}: unknown shape {obstacle.shape!r}")


def obstacles_in_base(obstacles_W, X_WB: RigidTransform) -> list[SceneObstacle]:
    """Scenario obstacles (world frame, axis-aligned in W) as :class:`SceneObstacle` in B."""
    X_BW = X_WB.inverse()
    return [
        SceneObstacle(ob.name, obstacle_shape(ob),
                      X_BW @ RigidTransform(np.asarray(ob.position, dtype=float)))
        for ob in obstacles_W
    ]


def table_in_base(table, X_WB: RigidTransform) -> SceneObstacle | None:
    """The scenario's table (world) as a box in B with the same footprint and top face,
    at least :data:`TABLE_MIN_DEPTH_M` deep; None if the table is disabled."""
    if not table.enabled:
        return None
    depth = max(float(table.thickness), TABLE_MIN_DEPTH_M)
    X_WT = RigidTransform([table.center_xy[0], table.center_xy[1], table.top_z - 0.5 * depth])
    return SceneObstacle(TABLE_NAME, Box(table.size_xy[0], table.size_xy[1], depth),
                         X_WB.inverse() @ X_WT)


def add_obstacles(plant, obstacles_W) -> list:
    """Register scenario obstacles (world frame) on ``plant``'s world body as collision
    (proximity) and visual geometry named ``OBSTACLE_PREFIX + name``. Call before
    ``plant.Finalize()`` (the station does; ``ClearanceMonitor`` finds them by the prefix).

    Returns:
        the collision GeometryIds, in the order of ``obstacles_W``.
    """
    body = plant.world_body()
    ids = []
    for ob in obstacles_W:
        shape = obstacle_shape(ob)
        X_WO = RigidTransform(np.asarray(ob.position, dtype=float))
        plant.RegisterVisualGeometry(body, X_WO, shape, f"{OBSTACLE_PREFIX}{ob.name}_visual",
                                     _OBSTACLE_RGBA)
        ids.append(plant.RegisterCollisionGeometry(
            body, X_WO, shape, f"{OBSTACLE_PREFIX}{ob.name}", CoulombFriction(0.5, 0.5)))
    return ids


def arm_collision_geometries(plant, model) -> dict:
    """{GeometryId: body} of every collision geometry on the TX90 ``model``'s bodies."""
    out = {}
    for index in plant.GetBodyIndices(model):
        body = plant.get_body(index)
        for geometry_id in plant.GetCollisionGeometriesForBody(body):
            out[geometry_id] = body
    return out


def is_excluded_self_pair(body_a, body_b) -> bool:
    """True if the body pair is in :data:`SELF_COLLISION_EXCLUDED_PAIRS`."""
    return frozenset((body_a.name(), body_b.name())) in SELF_COLLISION_EXCLUDED_PAIRS


@dataclasses.dataclass
class ControllerScene:
    """The built scene and its scratch contexts.

    ``context`` (the Diagram's), ``plant_context`` and ``scene_graph_context`` are scratch
    evaluation buffers, like ``EndEffectorKinematics``'s plant context: they hold no state;
    every user writes q (and v) with :meth:`set_state` before reading anything, and they
    must not be shared between simultaneously running simulations (threads).

    ``arm_geometries`` maps each arm GeometryId to its body; ``geometry_frames`` maps it to a
    plant frame G fixed at the geometry's pose on that body (so a witness point ``p_GC``
    returned by a distance query can go straight into a Jacobian query, no transform);
    ``obstacle_ids`` are in the order of ``obstacles_B``; ``table_id`` is None without a
    table.
    """

    diagram: object
    plant: object
    scene_graph: object
    model: object
    context: object
    plant_context: object
    scene_graph_context: object
    arm_geometries: dict
    geometry_frames: dict
    obstacle_ids: list
    table_id: object

    def set_state(self, q, v=None) -> None:
        """Write the joint positions (and velocities) into the scratch plant context."""
        self.plant.SetPositions(self.plant_context, self.model, q)
        if v is not None:
            self.plant.SetVelocities(self.plant_context, self.model, v)

    def query_object(self):
        """SceneGraph's QueryObject at the scratch context's q (distances in B)."""
        return self.scene_graph.get_query_output_port().Eval(self.scene_graph_context)


def make_controller_scene(
    mass_scale: float = 1.0,
    obstacles_B: Sequence[SceneObstacle] = (),
    table_B: SceneObstacle | None = None,
) -> ControllerScene:
    """A Diagram (MultibodyPlant with the TX90 + SceneGraph) of the controller's collision
    model in B, with the filters of the module docstring.

    Args:
        mass_scale: the nominal model's mass scale (``tx90.add_tx90``); it does not change
            distances but keeps the scene's plant the controller's own model.
        obstacles_B: anchored obstacles in B (see :func:`obstacles_in_base`).
        table_B: the table box in B (see :func:`table_in_base`), or None.
    """
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    plant.set_name("controller_scene_plant")
    model = tx90.add_tx90(plant, mass_scale=mass_scale)
    arm = arm_collision_geometries(plant, model)
    inspector = scene_graph.model_inspector()
    geometry_frames = {
        gid: plant.AddFrame(FixedOffsetFrame(f"{body.name()}_geometry_{k}", body.body_frame(),
                                             inspector.GetPoseInFrame(gid)))
        for k, (gid, body) in enumerate(arm.items())
    }
    world = plant.world_body()
    friction = CoulombFriction(0.5, 0.5)
    names = [ob.name for ob in obstacles_B]
    if len(set(names)) != len(names):
        raise ValueError(f"obstacle names must be unique, got {names}")
    obstacle_ids = [
        plant.RegisterCollisionGeometry(world, ob.X_BO, ob.shape, f"{OBSTACLE_PREFIX}{ob.name}",
                                        friction)
        for ob in obstacles_B
    ]
    table_id = None
    if table_B is not None:
        table_id = plant.RegisterCollisionGeometry(world, table_B.X_BO, table_B.shape,
                                                   TABLE_NAME, friction)
    plant.Finalize()

    declaration = CollisionFilterDeclaration()
    for pair in SELF_COLLISION_EXCLUDED_PAIRS:
        a, b = (plant.GetBodyByName(name, model) for name in pair)
        declaration.ExcludeBetween(GeometrySet(plant.GetCollisionGeometriesForBody(a)),
                                   GeometrySet(plant.GetCollisionGeometriesForBody(b)))
    if table_id is not None:
        for name in TABLE_EXCLUDED_BODIES:
            body = plant.GetBodyByName(name, model)
            declaration.ExcludeBetween(GeometrySet(plant.GetCollisionGeometriesForBody(body)),
                                       GeometrySet([table_id]))
    scene_graph.collision_filter_manager().Apply(declaration)

    diagram = builder.Build()
    diagram.set_name("controller_scene")
    context = diagram.CreateDefaultContext()
    return ControllerScene(
        diagram, plant, scene_graph, model, context, plant.GetMyMutableContextFromRoot(context),
        scene_graph.GetMyContextFromRoot(context), arm, geometry_frames, obstacle_ids, table_id,
    )
