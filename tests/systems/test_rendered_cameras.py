"""Rendered stereo cameras + colour-blob tracker against project_points of the true rig.

Renders are slow (~0.1 s a pair, ~1 s for VTK's start-up), so each test renders only a
few stereo pairs.
"""

import numpy as np
import pytest
from pydrake.geometry import (
    Box,
    GeometryInstance,
    PerceptionProperties,
    RenderLabel,
    Rgba,
    Role,
    SceneGraph,
    Sphere,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from stereo_vs import measurement
from stereo_vs import station as station_module
from stereo_vs.robot import tx90
from stereo_vs.scenario import CamerasConfig, RigPoseConfig, Scenario, TargetConfig
from stereo_vs.systems.rendered_cameras import (
    BLOB_STATUS_FIELDS,
    ColorBlobTracker,
    add_rendered_cameras,
    blob_status_index,
)
from stereo_vs.systems.stereo_cameras import PinholeStereoCameras
from stereo_vs.systems.world_motion import RigMotion, TargetMotion
from stereo_vs.vision.blob_tracker import Reason
from stereo_vs.vision.projection import PinholeIntrinsics, StereoRig, project_points

P_W_TARGET = np.array([0.0, -0.6, 0.6])
P_W_SPHERE = np.array([0.12, -0.55, 0.72])
SPHERE_RADIUS_M = 0.015  # the URDF's ee_marker sphere


def cameras_config(**kwargs) -> CamerasConfig:
    config = CamerasConfig(kind="rendered", **kwargs)
    config.rig_poses = [RigPoseConfig(position=[1.0, -1.6, 1.0], look_at=list(P_W_TARGET))]
    return config


def make_rig(config: CamerasConfig, k1: float = 0.0) -> StereoRig:
    R_CrCl, p_CrCl = station_module.rig_extrinsics(config.baseline_m, config.vergence_deg)
    left = station_module.intrinsics_from_config(config.left)
    right = PinholeIntrinsics(610.0, 605.0, 318.0, 243.0, 640, 480)
    if k1:
        left = PinholeIntrinsics(left.fx, left.fy, left.cx, left.cy, left.width, left.height, k1)
    return StereoRig(left, right, R_CrCl, p_CrCl)


def add_anchored(scene_graph, source_id, name, shape, p_W, rgba):
    geometry_id = scene_graph.RegisterAnchoredGeometry(
        source_id, GeometryInstance(RigidTransform(p_W), shape, name))
    perception = PerceptionProperties()
    perception.AddProperty("phong", "diffuse", Rgba(*rgba))
    perception.AddProperty("label", "id", RenderLabel(7))
    scene_graph.AssignRole(source_id, geometry_id, perception)


def build_scene(config, rig, obstacle_between=False, p_W_sphere=P_W_SPHERE):
    """SceneGraph with the target cube (TargetMotion), a red sphere and the rig (RigMotion)."""
    builder = DiagramBuilder()
    scene_graph = builder.AddSystem(SceneGraph())
    target = builder.AddNamedSystem(
        "target_motion", TargetMotion(scene_graph, TargetConfig(kind="static",
                                                                static_position=list(P_W_TARGET))))
    rig_motion = builder.AddNamedSystem(
        "rig_motion", RigMotion(scene_graph, config, -rig.R_CrCl.T @ rig.p_CrCl))
    for system in (target, rig_motion):
        builder.Connect(system.GetOutputPort("geometry_pose"),
                        scene_graph.get_source_pose_port(system.source_id()))
    source = scene_graph.RegisterSource("test_scene")
    add_anchored(scene_graph, source, "red_sphere", Sphere(SPHERE_RADIUS_M), p_W_sphere,
                 (1.0, 0.0, 0.0, 1.0))
    if obstacle_between:  # a grey box 30 cm in front of the cube, towards the rig
        p_W = P_W_TARGET + 0.3 * (np.asarray(config.rig_poses[0].position) - P_W_TARGET) / \
            np.linalg.norm(np.asarray(config.rig_poses[0].position) - P_W_TARGET)
        add_anchored(scene_graph, source, "obstacle", Box(0.15, 0.15, 0.15), p_W,
                     (0.5, 0.5, 0.5, 1.0))
    tracker = add_rendered_cameras(builder, scene_graph, rig_motion.frame_id(), rig, config)
    return builder.Build(), tracker, rig_motion


def true_pixels(rig, rig_motion, p_W):
    """((left px, ok), (right px, ok)) of a world point at t = 0."""
    p_Cl = rig_motion.pose(0.0).inverse().multiply(p_W)
    p_Cr = rig.R_CrCl @ p_Cl + rig.p_CrCl
    return project_points(rig.left, p_Cl), project_points(rig.right, p_Cr)


def read(diagram, tracker, context, marker):
    return measurement.unpack(
        tracker.GetOutputPort(measurement.port_name(marker)).Eval(
            tracker.GetMyContextFromRoot(context)))


def test_ports_period_and_latency_equal_the_pinhole_cameras():
    config = cameras_config(latency_s=0.01)
    rig = make_rig(config)
    pinhole = PinholeStereoCameras(rig, period_s=config.period_s, latency_s=config.latency_s)
    r = config.rendered
    tracker = ColorBlobTracker(
        (rig.left, rig.right),
        {m: (getattr(r, f"{m}_hsv_low"), getattr(r, f"{m}_hsv_high")) for m in measurement.MARKERS},
        period_s=config.period_s, latency_s=config.latency_s)
    for m in measurement.MARKERS:
        name = measurement.port_name(m)
        assert tracker.GetOutputPort(name).size() == pinhole.GetOutputPort(name).size() == 8
    assert tracker.GetOutputPort("blob_status").size() == 2 * 2 * len(BLOB_STATUS_FIELDS)
    assert [tracker.get_output_port(i).get_name() for i in range(tracker.num_output_ports())] \
        == [measurement.port_name(m) for m in measurement.MARKERS] + ["blob_status"]
    assert [tracker.get_input_port(i).get_name() for i in range(tracker.num_input_ports())] \
        == ["left_color_image", "right_color_image"]

    # With latency both have two events (capture, publish): none is "unique".
    assert tracker.GetUniquePeriodicDiscreteUpdateAttribute() is None
    assert pinhole.GetUniquePeriodicDiscreteUpdateAttribute() is None
    no_latency = [
        system.GetUniquePeriodicDiscreteUpdateAttribute()
        for system in (PinholeStereoCameras(rig, period_s=config.period_s),
                       ColorBlobTracker((rig.left, rig.right), {}, markers=(),
                                        period_s=config.period_s))
    ]
    assert [(e.period_sec(), e.offset_sec()) for e in no_latency] == [(0.03, 0.0)] * 2
    assert (tracker.period_s, tracker.latency_s) == (pinhole.period_s, pinhole.latency_s)
    # State outputs only: evaluating them (a 1 ms controller tick) never renders.
    assert not tracker.HasAnyDirectFeedthrough()
    context = tracker.CreateDefaultContext()
    for m in measurement.MARKERS:
        pixels, valid, _ = measurement.unpack(
            tracker.GetOutputPort(measurement.port_name(m)).Eval(context))
        assert not valid.any() and np.all(pixels == 0.0)
    with pytest.raises(ValueError, match="latency_s"):
        ColorBlobTracker((rig.left, rig.right), {}, markers=(), latency_s=0.03)
    with pytest.raises(ValueError, match="no HSV range"):
        ColorBlobTracker((rig.left, rig.right), {"target": ([0, 0, 0], [1, 1, 1])})


def test_cube_and_sphere_seen_by_both_cameras_near_their_projections():
    """Bounds: the sphere within 0.2 px (measured 0.08 px), the cube within 1 px (measured
    0.53 px) of the projected centres. Not 0: VTK's edge smoothing is not an exact coverage
    and the shading fades towards the rim, and a cube's silhouette centroid is not the
    projection of its centre (the faces turned to the camera weigh more)."""
    config = cameras_config()
    rig = make_rig(config)
    diagram, tracker, rig_motion = build_scene(config, rig)
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.5 * config.period_s)  # the capture at t = 0 (full frame)
    first = {m: read(diagram, tracker, simulator.get_context(), m)[0]
             for m in measurement.MARKERS}
    simulator.AdvanceTo(1.5 * config.period_s)  # t = 0.03, searched in the prediction window
    context = simulator.get_context()
    status = tracker.GetOutputPort("blob_status").Eval(tracker.GetMyContextFromRoot(context))
    for i, (marker, p_W, bound) in enumerate((("target", P_W_TARGET, 1.0),
                                              ("end_effector", P_W_SPHERE, 0.2))):
        pixels, valid, times = read(diagram, tracker, context, marker)
        assert valid.all(), marker
        np.testing.assert_allclose(times, [0.03, 0.03])
        # The scene is static and the render deterministic: window and full frame agree.
        np.testing.assert_allclose(pixels, first[marker], atol=1e-9)
        for j, (expected, ok) in enumerate(true_pixels(rig, rig_motion, p_W)):
            assert ok
            assert np.linalg.norm(pixels[j] - expected) < bound, (marker, j, pixels[j], expected)
            assert status[blob_status_index(i, j, "reason")] == Reason.OK
            assert status[blob_status_index(i, j, "area_px")] > 20
            np.testing.assert_allclose(  # no distortion: the image centroid is the pixel
                status[[blob_status_index(i, j, "image_u"), blob_status_index(i, j, "image_v")]],
                pixels[j], atol=1e-12)


def test_cube_behind_an_obstacle_is_invalid_and_the_sphere_still_valid():
    config = cameras_config()
    rig = make_rig(config)
    diagram, tracker, _ = build_scene(config, rig, obstacle_between=True)
    context = diagram.CreateDefaultContext()
    tracker_context = tracker.GetMyContextFromRoot(context)
    tracker_context.SetDiscreteState(tracker.EvalUniquePeriodicDiscreteUpdate(tracker_context))
    pixels, valid, _ = read(diagram, tracker, context, "target")
    assert not valid.any() and np.all(pixels == 0.0) and np.all(np.isfinite(pixels))
    _, valid, _ = read(diagram, tracker, context, "end_effector")
    assert valid.all()
    status = tracker.GetOutputPort("blob_status").Eval(tracker_context)
    for j in range(2):
        assert Reason(status[blob_status_index(0, j, "reason")]) in (Reason.NOT_FOUND,
                                                                     Reason.TOO_SMALL)


def test_latency_publishes_later_with_the_exposure_time_and_distortion_moves_the_pixel():
    config = cameras_config(latency_s=0.012)
    rig = make_rig(config, k1=-0.25)
    X_WCl = RigMotion(None, config, np.zeros(3)).pose(0.0)
    p_Cl = np.array([0.55, 0.35, 1.6])  # far off-axis, where k1 moves the pixel
    p_W = X_WCl.multiply(p_Cl)
    diagram, tracker, rig_motion = build_scene(config, rig, p_W_sphere=p_W)
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.011)
    _, valid, _ = read(diagram, tracker, simulator.get_context(), "end_effector")
    assert not valid.any()  # captured at 0, not published yet
    simulator.AdvanceTo(0.013)
    pixels, valid, times = read(diagram, tracker, simulator.get_context(), "end_effector")
    assert valid.all() and np.all(times == 0.0)
    (left, _), (right, _) = true_pixels(rig, rig_motion, p_W)
    ideal = project_points(
        PinholeIntrinsics(rig.left.fx, rig.left.fy, rig.left.cx, rig.left.cy, 640, 480), p_Cl)[0]
    assert np.linalg.norm(left - ideal) > 5.0  # the distortion matters here
    assert np.linalg.norm(pixels[0] - left) < 0.2
    assert np.linalg.norm(pixels[1] - right) < 0.2


def test_the_arm_urdf_marker_is_seen_where_the_station_projects_it():
    """The TX90 URDF's red ee_marker visual has a perception role (Drake gives URDF visuals
    illustration and perception), and the rendered arm's marker is found within 0.2 px of
    the projection of the point the station calls the end-effector."""
    scenario = Scenario()
    scenario.target.kind = "static"
    scenario.cameras.kind = "rendered"
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=1e-3)
    model = tx90.add_tx90(plant, X_WB=station_module.base_pose(scenario))
    plant.Finalize()
    plant.SetDefaultPositions(model, np.radians(scenario.robot.q_initial_deg))
    marker_body = plant.GetBodyByName(tx90.MARKER_FRAME, model)
    inspector = scene_graph.model_inspector()
    red = []
    for geometry_id in plant.GetVisualGeometriesForBody(marker_body):
        props = inspector.GetPerceptionProperties(geometry_id)
        assert props is not None
        assert inspector.GetIllustrationProperties(geometry_id) is not None
        rgba = props.GetProperty("phong", "diffuse")
        if (rgba.r(), rgba.g(), rgba.b()) == (1.0, 0.0, 0.0):
            red.append(inspector.GetShape(geometry_id))
    assert len(red) == 1 and isinstance(red[0], Sphere) and red[0].radius() == SPHERE_RADIUS_M
    assert inspector.NumGeometriesWithRole(Role.kPerception) > 0

    rig = station_module.true_rig(scenario)
    rig_motion = builder.AddNamedSystem(
        "rig_motion", RigMotion(scene_graph, scenario.cameras, -rig.R_CrCl.T @ rig.p_CrCl))
    builder.Connect(rig_motion.GetOutputPort("geometry_pose"),
                    scene_graph.get_source_pose_port(rig_motion.source_id()))
    tracker = add_rendered_cameras(builder, scene_graph, rig_motion.frame_id(), rig,
                                   scenario.cameras, markers=("end_effector",))
    marker = builder.AddNamedSystem(
        "marker_position",
        station_module.MarkerPosition(plant, marker_body, tx90.p_MarkerFrame_Marker))
    builder.Connect(plant.get_body_poses_output_port(), marker.get_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    tracker_context = tracker.GetMyContextFromRoot(context)
    tracker_context.SetDiscreteState(tracker.EvalUniquePeriodicDiscreteUpdate(tracker_context))
    pixels, valid, _ = read(diagram, tracker, context, "end_effector")
    p_W = marker.get_output_port().Eval(marker.GetMyContextFromRoot(context))
    assert valid.all()
    for j, (expected, ok) in enumerate(true_pixels(rig, rig_motion, p_W)):
        assert ok and np.linalg.norm(pixels[j] - expected) < 0.2, (j, pixels[j], expected)
