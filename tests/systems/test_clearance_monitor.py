"""ClearanceMonitor (true world, for metrics) and the station-side obstacle registration:
distances against closed forms and against Drake's own signed distance to a large box,
and the controller's base-frame scene against the world-frame monitor."""

import itertools

import numpy as np
import pytest
from pydrake.geometry import Box, Capsule, Cylinder
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, CoulombFriction
from pydrake.systems.framework import DiagramBuilder

from stereo_vs import station
from stereo_vs.robot import controller_scene as cs
from stereo_vs.robot import tx90
from stereo_vs.scenario import ConstraintsConfig, ObstacleConfig, Scenario, TableConfig
from stereo_vs.systems.clearance_monitor import CLEARANCE_NAMES, ClearanceMonitor, lowest_point_z
from stereo_vs.systems.constraint_forces import STATUS, ConstraintForces

RNG_SEED = 77
Q_FAR = np.radians([-90.0, 30.0, 90.0, 0.0, -30.0, 0.0])
Q_TABLE = np.radians([-90.0, 90.0, 60.0, 0.0, -30.0, 0.0])
Q_FOLDED = np.radians([19.0, -32.0, -128.0, 0.0, -105.0, 0.0])
X_WB_MOVED = RigidTransform(RollPitchYaw(0.0, 0.0, np.radians(30.0)), [0.1, -0.2, 0.0])


class World:
    """A station-like world: the true arm at X_WB, the table, obstacles, the monitor."""

    def __init__(self, obstacles_W=(), table=None, X_WB=None, extra_box=None):
        builder = DiagramBuilder()
        self.plant, self.scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        self.model = tx90.add_tx90(self.plant, X_WB=X_WB or RigidTransform())
        if table is not None:
            station.add_table(self.plant, table)
        self.obstacle_ids = cs.add_obstacles(self.plant, obstacles_W)
        self.extra_id = None
        if extra_box is not None:  # a reference geometry, not an obstacle (no prefix)
            self.extra_id = self.plant.RegisterCollisionGeometry(
                self.plant.world_body(), extra_box[1], extra_box[0], "reference_box",
                CoulombFriction(0.5, 0.5))
        self.plant.Finalize()
        self.monitor = builder.AddSystem(ClearanceMonitor(
            self.plant, self.scene_graph, self.model,
            table_top_z=None if table is None else table.top_z))
        builder.Connect(self.scene_graph.get_query_output_port(),
                        self.monitor.GetInputPort("query_object"))
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()

    def clearance(self, q):
        self.plant.SetPositions(self.plant.GetMyMutableContextFromRoot(self.context),
                                self.model, q)
        monitor_context = self.monitor.GetMyMutableContextFromRoot(self.context)
        self.monitor.GetInputPort("q").FixValue(monitor_context, q)
        return self.monitor.GetOutputPort("clearance").Eval(monitor_context).copy()

    def query(self):
        return self.scene_graph.get_query_output_port().Eval(
            self.scene_graph.GetMyContextFromRoot(self.context))


def marker_position(q, X_WB=None):
    plant = tx90.make_tx90_plant(X_WB=X_WB)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    frame = plant.GetFrameByName(tx90.MARKER_FRAME)
    return (frame.CalcPoseInWorld(context).translation(),
            frame.CalcPoseInWorld(context).rotation().matrix()[:, 2])


def ball_beyond_marker(q, gap, radius=0.03, X_WB=None, name="ball"):
    tip, axis = marker_position(q, X_WB)
    centre = tip + (0.015 + gap + radius) * axis
    return ObstacleConfig(name=name, shape="sphere", size=[radius], position=list(centre))


def test_ports_layout_and_nothing_to_measure():
    world = World()
    assert [world.monitor.get_input_port(i).get_name() for i in range(2)] == [
        "query_object", "q"]
    assert world.monitor.get_output_port(0).get_name() == "clearance"
    assert CLEARANCE_NAMES == ("min_obstacle_distance_m", "min_self_distance_m",
                               "min_table_clearance_m", "min_elbow_margin_deg")
    c = world.clearance(Q_FAR)
    assert c[0] == np.inf and c[2] == np.inf  # no obstacle, no table
    assert np.isfinite(c[1]) and c[1] > 0.1
    assert c[3] == pytest.approx(90.0)


def test_obstacle_distance_against_the_closed_form_and_registration():
    obstacles = [ball_beyond_marker(Q_FAR, gap=0.04),
                 ObstacleConfig(name="pillar", shape="cylinder", size=[0.05, 0.4],
                                position=[1.5, 1.5, 0.2]),
                 ObstacleConfig(name="crate", shape="box", size=[0.2, 0.2, 0.2],
                                position=[-1.5, 1.5, 0.1])]
    world = World(obstacles)
    inspector = world.scene_graph.model_inspector()
    assert [inspector.GetName(g) for g in world.obstacle_ids] == [
        "obstacle::ball", "obstacle::pillar", "obstacle::crate"]
    assert world.clearance(Q_FAR)[0] == pytest.approx(0.04, abs=1e-9)
    with pytest.raises(ValueError, match="unknown shape"):
        cs.obstacle_shape(ObstacleConfig(shape="torus"))


def test_table_clearance_is_the_lowest_point_and_matches_drakes_distance_to_a_big_box():
    table = TableConfig()
    # Reference: a 20 m x 20 m x 1 m box whose top face is the table top; the signed
    # distance of a geometry above it is its lowest point's height (Drake's own query).
    reference = (Box(20.0, 20.0, 1.0), RigidTransform([0.0, 0.0, table.top_z - 0.5]))
    world = World(table=table, extra_box=reference)
    excluded = {b for g, b in cs.arm_collision_geometries(world.plant, world.model).items()
                if b.name() in cs.TABLE_EXCLUDED_BODIES}
    rng = np.random.default_rng(RNG_SEED)
    for q in [Q_TABLE, *rng.uniform(tx90.POSITION_LOWER, tx90.POSITION_UPPER, size=(6, 6))]:
        clearance = world.clearance(q)[2]
        arm = cs.arm_collision_geometries(world.plant, world.model)
        expected = min(
            world.query().ComputeSignedDistancePairClosestPoints(g, world.extra_id).distance
            for g, body in arm.items() if body not in excluded
        )
        if expected > 0.0:  # above the top: the distance is the height (inside: depth)
            # 1e-5 m: Drake's box-cylinder distance is iterative (GJK), ~1e-6 m accurate.
            assert clearance == pytest.approx(expected, abs=1e-5)
        else:
            assert clearance <= 1e-6
    assert 0.0 < world.clearance(Q_TABLE)[2] < 0.03


@pytest.mark.parametrize("kind", ["cylinder", "capsule"])
def test_lowest_point_of_tilted_round_shapes_matches_sampled_surfaces(kind):
    shape = Cylinder(0.04, 0.3) if kind == "cylinder" else Capsule(0.05, 0.25)
    X = RigidTransform(RollPitchYaw(0.7, 0.3, -0.4), [0.2, -0.1, 0.6])
    R, half = X.rotation().matrix(), 0.5 * shape.length()
    t = np.linspace(0.0, 2.0 * np.pi, 20001)
    if kind == "cylinder":  # the two rims
        rim = np.stack([np.cos(t), np.sin(t), np.zeros_like(t)])
        points = [X @ (shape.radius() * rim + np.array([[0], [0], [s * half]]))
                  for s in (-1, 1)]
        sampled = min(p[2].min() for p in points)
    else:  # the two end spheres
        sampled = min((X @ np.array([0, 0, s * half]))[2] - shape.radius() for s in (-1, 1))
    assert R[2, 2] ** 2 < 0.95  # really tilted
    assert lowest_point_z(shape, X) == pytest.approx(sampled, abs=1e-8)


def test_lowest_point_of_a_rotated_box_is_its_lowest_corner():
    box = Box(0.3, 0.2, 0.1)
    X = RigidTransform(RollPitchYaw(0.4, -0.7, 1.1), [0.1, 0.2, 0.5])
    corners = [X @ (0.5 * np.array(s) * box.size())
               for s in itertools.product((-1, 1), repeat=3)]
    assert lowest_point_z(box, X) == pytest.approx(min(c[2] for c in corners), abs=1e-12)


def test_self_distance_and_elbow_margin():
    world = World()
    folded = world.clearance(Q_FOLDED)
    assert folded[1] == pytest.approx(0.0373, abs=1e-4)  # link_1 vs the marker
    assert folded[3] == pytest.approx(128.0)
    q = Q_FAR.copy()
    q[2] = np.radians(-3.0)
    assert world.clearance(q)[3] == pytest.approx(3.0)


def test_controller_scene_in_B_matches_the_true_world_in_W():
    """obstacles_in_base / table_in_base with a moved, yawed base: the controller's distances
    (in B) equal the monitor's (in W) where both measure the same thing."""
    obstacles = [ball_beyond_marker(Q_FAR, gap=0.05, X_WB=X_WB_MOVED)]
    table = TableConfig()
    world = World(obstacles, table, X_WB=X_WB_MOVED)
    scene = cs.make_controller_scene(1.3, cs.obstacles_in_base(obstacles, X_WB_MOVED),
                                     cs.table_in_base(table, X_WB_MOVED))
    forces = ConstraintForces(scene, ConstraintsConfig(enabled=True))
    context = forces.CreateDefaultContext()
    forces.GetInputPort("v").FixValue(context, np.zeros(6))
    for q in (Q_FAR, Q_TABLE, Q_FOLDED):
        forces.GetInputPort("q").FixValue(context, q)
        status = forces.GetOutputPort("constraint_status").Eval(context)
        truth = world.clearance(q)
        for k, name in ((0, "min_obstacle_distance_m"), (1, "min_self_distance_m"),
                        (2, "min_table_clearance_m")):
            if truth[k] < forces.query_range:  # the controller's values are capped there
                assert status[STATUS[name]] == pytest.approx(truth[k], abs=1e-6), (q, name)
            else:
                assert status[STATUS[name]] == pytest.approx(forces.query_range)
        assert status[STATUS["elbow_margin_deg"]] == pytest.approx(truth[3])


def test_on_the_real_station_ports():
    scenario = Scenario()
    st = station.make_station(scenario)
    builder = DiagramBuilder()
    builder.AddNamedSystem("station", st.diagram)
    monitor = builder.AddNamedSystem("clearance", ClearanceMonitor(
        st.plant, st.scene_graph, st.model, table_top_z=scenario.table.top_z))
    builder.Connect(st.diagram.GetOutputPort("query_object"),
                    monitor.GetInputPort("query_object"))
    builder.Connect(st.diagram.GetOutputPort("tx90.position_measured"),
                    monitor.GetInputPort("q"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    st.diagram.GetInputPort("tx90.torque_commanded").FixValue(
        st.diagram.GetMyContextFromRoot(context), np.zeros(6))
    c = monitor.GetOutputPort("clearance").Eval(monitor.GetMyContextFromRoot(context))
    expected = World(table=scenario.table, X_WB=st.X_WB).clearance(
        np.radians(scenario.robot.q_initial_deg))
    np.testing.assert_allclose(c, expected, atol=1e-12)


def test_non_finite_q_is_a_clear_error():
    world = World()
    world.clearance(Q_FAR)
    monitor_context = world.monitor.GetMyMutableContextFromRoot(world.context)
    world.monitor.GetInputPort("q").FixValue(monitor_context, np.full(6, np.nan))
    with pytest.raises(RuntimeError, match="non-finite"):
        world.monitor.GetOutputPort("clearance").Eval(monitor_context)
