"""The station: its interface (the hardware's names), its truth ports, and both camera kinds."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from stereo_vs import measurement
from stereo_vs.robot import controller_scene, tx90
from stereo_vs.scenario import load_scenario
from stereo_vs.station import make_station
from stereo_vs.trajectories import look_at_rotation
from stereo_vs.vision.projection import project_points, transform_points

SMALL_CAMERAS = [
    f"cameras.{side}.{key}={value}"
    for side in ("left", "right")
    for key, value in (("fx", 600), ("fy", 600), ("cx", 320), ("cy", 240), ("width", 640),
                       ("height", 480))
]


def _ports(system, kind):
    n = system.num_input_ports() if kind == "in" else system.num_output_ports()
    get = system.get_input_port if kind == "in" else system.get_output_port
    return {get(i).get_name(): get(i).size() for i in range(n)
            if get(i).get_data_type().name == "kVectorValued"}


@pytest.mark.parametrize("kind", ["pinhole", "rendered"])
def test_station_interface_is_the_same_for_both_camera_kinds(kind):
    station = make_station(load_scenario("tx90_circle", [f"cameras.kind={kind}", *SMALL_CAMERAS]))
    assert _ports(station.diagram, "in") == {"tx90.torque_commanded": 6}
    outputs = _ports(station.diagram, "out")
    for name, size in (("tx90.position_measured", 6), ("tx90.velocity_measured", 6),
                       ("tx90.torque_measured", 6), ("truth.p_W_target", 3),
                       ("truth.p_W_end_effector", 3), ("truth.X_WCl", 12), ("truth.R_ClB", 9)):
        assert outputs[name] == size
    for m in measurement.MARKERS:
        assert outputs[measurement.port_name(m)] == measurement.SIZE


@pytest.mark.parametrize("kind", ["pinhole", "rendered"])
def test_station_cameras_see_both_markers_where_the_truth_projects(kind):
    # The target 15 cm from the marker: on the circle's start point the cube would hide it.
    s = load_scenario("tx90_circle", [f"cameras.kind={kind}", "cameras.pixel_noise_std_px=0",
                                      "target.kind=static",
                                      "target.static_position=[0, -0.75, 0.5]",
                                      *SMALL_CAMERAS])
    station = make_station(s)
    d = station.diagram
    simulator = Simulator(d)
    context = simulator.get_mutable_context()
    # Hold the arm up with its own gravity torque so it does not sag between frames.
    plant = station.plant
    plant_context = plant.GetMyContextFromRoot(context)
    d.GetInputPort("tx90.torque_commanded").FixValue(
        context, -plant.CalcGravityGeneralizedForces(plant_context))
    simulator.AdvanceTo(0.031)  # one capture at t = 0.03
    pose = s.cameras.rig_poses[0]
    R_WCl = look_at_rotation(pose.position, pose.look_at, pose.roll_deg)
    for m, truth in (("target", "truth.p_W_target"), ("end_effector", "truth.p_W_end_effector")):
        vector = d.GetOutputPort(measurement.port_name(m)).Eval(context)
        pixels, valid, t = measurement.unpack(vector)
        assert valid.all(), m
        np.testing.assert_allclose(t, 0.03)
        p_W = d.GetOutputPort(truth).Eval(context)
        p_Cl = transform_points(R_WCl.T, -R_WCl.T @ np.asarray(pose.position), p_W)
        expected, _ = project_points(station.rig.left, p_Cl)  # one point in, (2,) out
        # Pinhole: exact projection (noise off; the target moved < 1 mm in the 1 ms since the
        # capture). Rendered: the blob centroid of a cube / shaded sphere, within 1 px.
        tolerance = 0.05 if kind == "pinhole" else 1.0
        np.testing.assert_allclose(pixels[0], expected, atol=tolerance)


def test_marker_truth_is_the_forward_kinematics_of_the_marker_frame():
    s = load_scenario("tx90_circle")
    station = make_station(s)
    context = station.diagram.CreateDefaultContext()
    plant = station.plant
    plant_context = plant.GetMyContextFromRoot(context)
    X_WM = plant.CalcRelativeTransform(plant_context, plant.world_frame(),
                                       plant.GetFrameByName(tx90.MARKER_FRAME))
    np.testing.assert_allclose(
        station.diagram.GetOutputPort("truth.p_W_end_effector").Eval(context),
        X_WM.translation(), atol=1e-12)
    # The truth R_ClB is R_ClW R_WB.
    pose = s.cameras.rig_poses[0]
    R_WCl = look_at_rotation(pose.position, pose.look_at, pose.roll_deg)
    R_ClB = R_WCl.T @ station.X_WB.rotation().matrix()
    np.testing.assert_allclose(
        station.diagram.GetOutputPort("truth.R_ClB").Eval(context), R_ClB.ravel(), atol=1e-12)


@pytest.mark.parametrize("lifted", [False, True])
def test_lifted_torque_limits_reach_the_plant_itself(lifted):
    # The plant clamps actuation to its actuators' effort limits (as a drive would), besides
    # the station's own clip: a scenario that lifts the limits must lift both.
    s = load_scenario("tx90_circle", [f"robot.torque_limits_lifted={str(lifted).lower()}"])
    station = make_station(s)
    plant = station.plant
    limits = [plant.get_joint_actuator(i).effort_limit()
              for i in plant.GetJointActuatorIndices(station.model)]
    context = station.diagram.CreateDefaultContext()
    command = np.array([0.0, 3000.0, 0.0, 0.0, 0.0, 0.0])
    station.diagram.GetInputPort("tx90.torque_commanded").FixValue(context, command)
    applied = station.diagram.GetOutputPort("tx90.torque_measured").Eval(context)
    if lifted:
        assert np.all(np.isinf(limits))
        assert applied[1] == 3000.0
    else:
        np.testing.assert_array_equal(limits, tx90.TORQUE_LIMIT)
        assert applied[1] == tx90.TORQUE_LIMIT[1]


def test_truth_clearance_equals_the_all_pairs_query_as_the_arm_moves():
    """The clearance monitor measures only the pairs that count (found once); its minima must
    be those of every pair the scene reports, for configurations other than the first."""
    s = load_scenario("hri_obstacle")
    station = make_station(s)
    context = station.diagram.CreateDefaultContext()
    plant, monitor = station.plant, station.diagram.GetSubsystemByName("clearance_monitor")
    plant_context = plant.GetMyContextFromRoot(context)
    arm = controller_scene.arm_collision_geometries(plant, station.model)
    inspector = station.scene_graph.model_inspector()
    rng = np.random.default_rng(3)
    for _ in range(6):
        q = np.radians(s.robot.q_initial_deg) + rng.normal(scale=0.4, size=6)
        plant.SetPositions(plant_context, station.model, q)
        clearance = station.diagram.GetOutputPort("truth.clearance").Eval(context)
        query = monitor.GetInputPort("query_object").Eval(
            monitor.GetMyContextFromRoot(context))
        self_d, obstacle_d = [np.inf], [np.inf]
        for pair in query.ComputeSignedDistancePairwiseClosestPoints():
            a, b = arm.get(pair.id_A), arm.get(pair.id_B)
            if a is not None and b is not None:
                if not controller_scene.is_excluded_self_pair(a, b):
                    self_d.append(pair.distance)
            elif a is not None or b is not None:
                other = pair.id_B if a is not None else pair.id_A
                if inspector.GetName(other).startswith(controller_scene.OBSTACLE_PREFIX):
                    obstacle_d.append(pair.distance)
        assert clearance[0] == min(obstacle_d) < np.inf
        assert clearance[1] == min(self_d)


@pytest.mark.parametrize("kind", ["pinhole", "rendered"])
def test_the_cube_and_rig_geometry_exist_only_where_they_are_seen(kind):
    # Rendered cameras see them (and so would Meshcat); pinhole cameras project the points.
    station = make_station(load_scenario("tx90_circle", [f"cameras.kind={kind}", *SMALL_CAMERAS]))
    inspector = station.scene_graph.model_inspector()
    names = {inspector.GetName(g) for g in inspector.GetAllGeometryIds()}
    seen = kind == "rendered"
    assert {"target_cube", "camera_left", "rig_bar"} <= names if seen else not (
        {"target_cube", "camera_left", "rig_bar"} & names)
    assert (station.rig_motion.frame_id() is not None) == seen
    # The truth the loggers read is there either way.
    context = station.diagram.CreateDefaultContext()
    assert np.all(np.isfinite(station.diagram.GetOutputPort("truth.p_W_target").Eval(context)))
