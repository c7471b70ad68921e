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

_IGNORED, _SELF, _OBSTACLE = range(3)  # what a signed-distance pair is, for the minima


def _shape_extent(shape) -> tuple:
    """``(kind, half_length, radius, size)`` of a Capsule, Cylinder, Sphere or Box: what
    :func:`lowest_point_z` needs, read from the shape once (pybind calls are not free)."""
    if isinstance(shape, Sphere):
        return Sphere, 0.0, shape.radius(), None
    if isinstance(shape, Capsule | Cylinder):
        return type(shape), 0.5 * shape.length(), shape.radius(), None
    if isinstance(shape, Box):
        return Box, 0.0, 0.0, np.asarray(shape.size(), float)
    raise ValueError(f"lowest_point_z: unsupported shape {shape}")


def _lowest_point_z(extent: tuple, z_row) -> float:
    """:func:`lowest_point_z` from :func:`_shape_extent` and the pose's world-z row
    ``[R_zx, R_zy, R_zz, p_z]`` (z components of the G axes, then the centre's z)."""
    kind, half_length, radius, size = extent
    centre_z = float(z_row[3])
    if kind is Sphere:
        return centre_z - radius
    if kind is Capsule:
        return centre_z - half_length * abs(z_row[2]) - radius
    if kind is Cylinder:
        # Rim of the lower end cap: the disc's lowest point lies radius * |horizontal part|
        # of its normal below the cap centre.
        return (centre_z - half_length * abs(z_row[2])
                - radius * math.sqrt(max(0.0, 1.0 - z_row[2] ** 2)))
    return centre_z - 0.5 * float(np.abs(z_row[:3]) @ size)


def lowest_point_z(shape, X_WG) -> float:
    """The lowest world z [m] of a Capsule, Cylinder, Sphere or Box at pose X_WG."""
    return _lowest_point_z(_shape_extent(shape), X_WG.GetAsMatrix34()[2])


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
    counted pairs (found once, by the first all-pairs query) without a distance cap (true
    distances, not the controller's capped ones).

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
            (gid, _shape_extent(inspector.GetShape(gid))) for gid, body in self._arm.items()
            if body.name() not in controller_scene.TABLE_EXCLUDED_BODIES
        ]
        self._geometry = arm_geometry or singularity.ArmGeometry()
        self._pairs = None  # [(id_A, id_B)] by _IGNORED / _SELF / _OBSTACLE, on first use
        self._query = self.DeclareAbstractInputPort("query_object",
                                                    AbstractValue.Make(QueryObject()))
        self._q = self.DeclareVectorInputPort("q", plant.num_positions(model))
        # Only its inputs, not all sources (every tick's time and state changes would
        # invalidate it and notify its dependents). The QueryObject's value never changes
        # (SceneGraph computes the poses when queried) and the arm's geometry moves with q
        # only (the obstacles and the table are welded): q is what invalidates it.
        self.DeclareVectorOutputPort("clearance", len(CLEARANCE_NAMES), self._calc,
                                     prerequisites_of_calc={self._query.ticket(),
                                                            self._q.ticket()})

    def _pair_kind(self, id_A, id_B) -> int:
        """Which minimum a geometry pair enters (_IGNORED, _SELF or _OBSTACLE)."""
        a, b = self._arm.get(id_A), self._arm.get(id_B)
        if a is not None and b is not None:
            return _IGNORED if controller_scene.is_excluded_self_pair(a, b) else _SELF
        if (a is not None and id_B in self._obstacles) or (
                b is not None and id_A in self._obstacles):
            return _OBSTACLE
        return _IGNORED

    def _calc(self, context, output):
        q = self._q.Eval(context)
        if not np.all(np.isfinite(q)):
            raise RuntimeError(f"ClearanceMonitor: non-finite joint positions {q}")
        query = self._query.Eval(context)
        if self._pairs is None:  # which pairs count: from the first query (fixed by the
            # geometry and its collision filters), then only those pairs are measured
            self._pairs = ([], [], [])
            for pair in query.ComputeSignedDistancePairwiseClosestPoints():
                self._pairs[self._pair_kind(pair.id_A, pair.id_B)].append((pair.id_A, pair.id_B))
        self_distance, obstacle = (
            min((query.ComputeSignedDistancePairClosestPoints(a, b).distance
                 for a, b in self._pairs[kind]), default=math.inf)
            for kind in (_SELF, _OBSTACLE)
        )
        table = math.inf
        if self._table_top_z is not None:
            table = min(_lowest_point_z(extent, query.GetPoseInWorld(gid).GetAsMatrix34()[2])
                        for gid, extent in self._above_table) - self._table_top_z
        elbow = math.degrees(singularity.elbow_margin(q[2], self._geometry))
        output.SetFromVector([obstacle, self_distance, table, elbow])
