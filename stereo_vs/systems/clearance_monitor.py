"""True-world clearances of the arm, for metrics only (the controller never reads them)."""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Box, Capsule, Cylinder, QueryObject, Role, Sphere
from pydrake.systems.framework import LeafSystem

from stereo_vs.constraints import singularity
from stereo_vs.robot import controller_scene

#: ``clearance`` layout.
CLEARANCE_NAMES: tuple[str, ...] = (
    "min_obstacle_distance_m", "min_self_distance_m", "min_table_clearance_m",
    "min_elbow_margin_deg",
)


def lowest_point_z(shape, X_WG) -> float:
    """The lowest world z [m] of a Capsule, Cylinder, Sphere or Box at pose X_WG."""
    z_axis = X_WG.rotation().matrix()[2]  # the world-z row: z components of the G axes
    centre_z = float(X_WG.translation()[2])
    if isinstance(shape, Sphere):
        return centre_z - shape.radius()
    if isinstance(shape, Capsule):
        return centre_z - 0.5 * shape.length() * abs(z_axis[2]) - shape.radius()
    if isinstance(shape, Cylinder):
        # Rim of the lower end cap: the disc's lowest point lies radius * |horizontal part|
        # of its normal below the cap centre.
        return (centre_z - 0.5 * shape.length() * abs(z_axis[2])
                - shape.radius() * math.sqrt(max(0.0, 1.0 - z_axis[2] ** 2)))
    if isinstance(shape, Box):
        return centre_z - 0.5 * float(np.abs(z_axis) @ shape.size())
    raise ValueError(f"lowest_point_z: unsupported shape {shape}")


class ClearanceMonitor(LeafSystem):
    """Clearances of the true arm in the station's world W.

    .. pydrake_system::

        name: ClearanceMonitor
        input_ports:
        - query_object
        - q
        output_ports:
        - clearance

    Inputs: ``query_object`` (the station's SceneGraph query port, exported as
    ``query_object``); ``q`` (6) [rad], the true joint positions (``tx90.position_measured``).

    Output ``clearance`` (4), laid out by ``CLEARANCE_NAMES``:
    ``[min_obstacle_distance_m, min_self_distance_m, min_table_clearance_m,
    min_elbow_margin_deg]``: the smallest signed distance between an arm geometry and an
    obstacle (geometry named with ``controller_scene.OBSTACLE_PREFIX``, registered by
    ``controller_scene.add_obstacles``); the smallest signed distance between two arm
    geometries, skipping ``SELF_COLLISION_EXCLUDED_PAIRS`` (pairs near by construction; the
    station's plant already filters adjacent and welded bodies); the lowest point of any
    arm geometry (except ``TABLE_EXCLUDED_BODIES``, which stand on it) above the table top
    plane ``z = table_top_z``, from the exact shapes; and the elbow margin ``|q3 + phi|``
    [deg]. A quantity with nothing to measure (no obstacle, no table) is ``+inf``. Negative
    distances are penetrations.

    Direct feedthrough, no state: evaluate it where metrics are logged. It queries all
    pairs without a distance cap (true distances, not the controller's capped ones).

    Args:
        plant: the station's finalized MultibodyPlant (registered with ``scene_graph``).
        scene_graph: the station's SceneGraph.
        model: the TX90 model instance (default: the instance named ``tx90``).
        table_top_z: the table top height in W [m], or None without a table.
        arm_geometry: which elbow singularity the margin measures (default wrist centre,
            q3 = 0), as in ``ConstraintForces``.
    """

    def __init__(self, plant, scene_graph, model=None, table_top_z: float | None = None,
                 arm_geometry: singularity.ArmGeometry | None = None):
        super().__init__()
        if model is None:
            model = plant.GetModelInstanceByName("tx90")
        self._arm = controller_scene.arm_collision_geometries(plant, model)
        inspector = scene_graph.model_inspector()
        self._obstacles = {
            gid for gid in inspector.GetAllGeometryIds(Role.kProximity)
            if inspector.GetName(gid).startswith(controller_scene.OBSTACLE_PREFIX)
        }
        self._table_top_z = None if table_top_z is None else float(table_top_z)
        self._above_table = [
            (gid, inspector.GetShape(gid)) for gid, body in self._arm.items()
            if body.name() not in controller_scene.TABLE_EXCLUDED_BODIES
        ]
        self._geometry = arm_geometry or singularity.ArmGeometry()
        self._query = self.DeclareAbstractInputPort("query_object",
                                                    AbstractValue.Make(QueryObject()))
        self._q = self.DeclareVectorInputPort("q", plant.num_positions(model))
        self.DeclareVectorOutputPort("clearance", len(CLEARANCE_NAMES), self._calc)

    def _calc(self, context, output):
        q = self._q.Eval(context)
        if not np.all(np.isfinite(q)):
            raise RuntimeError(f"ClearanceMonitor: non-finite joint positions {q}")
        query = self._query.Eval(context)
        obstacle, self_distance = math.inf, math.inf
        for pair in query.ComputeSignedDistancePairwiseClosestPoints():
            a, b = self._arm.get(pair.id_A), self._arm.get(pair.id_B)
            if a is not None and b is not None:
                if not controller_scene.is_excluded_self_pair(a, b):
                    self_distance = min(self_distance, pair.distance)
            elif (a is not None and pair.id_B in self._obstacles) or (
                    b is not None and pair.id_A in self._obstacles):
                obstacle = min(obstacle, pair.distance)
        table = math.inf
        if self._table_top_z is not None:
            table = min(lowest_point_z(shape, query.GetPoseInWorld(gid))
                        for gid, shape in self._above_table) - self._table_top_z
        elbow = math.degrees(singularity.elbow_margin(q[2], self._geometry))
        output.SetFromVector([obstacle, self_distance, table, elbow])
