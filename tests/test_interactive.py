"""The interactive run's inputs: the ``sliders`` target kind, the rig offset, and the loop.

Driven by fixed or scripted offsets (no Meshcat): the station's inputs move the cube and the
rig exactly as fixed, the loop's rate limit bounds each chunk's step, and the log records it.
"""

import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from stereo_vs import interactive
from stereo_vs.scenario import ScenarioError, load_scenario
from stereo_vs.station import make_station
from stereo_vs.systems.world_motion import RigMotion, TargetMotion


def _motions(scenario):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 1e-3)
    plant.Finalize()
    target = builder.AddSystem(TargetMotion(scene_graph, scenario.target, seed=scenario.seed))
    rig = builder.AddSystem(RigMotion(scene_graph, scenario.cameras, [0.3, 0.0, 0.0]))
    builder.ExportInput(target.GetInputPort("target_offset_W"), "target_offset_W")
    builder.ExportInput(rig.GetInputPort("rig_offset_W"), "rig_offset_W")
    for system in (target, rig):
        builder.Connect(system.GetOutputPort("geometry_pose"),
                        scene_graph.get_source_pose_port(system.source_id()))
    return builder.Build(), target, rig


def test_slider_target_and_rig_follow_their_offset_inputs():
    s = load_scenario("hri_sliders", ["target.occlusions=[[0.5, 1.0]]"])
    diagram, target, rig = _motions(s)
    context = diagram.CreateDefaultContext()
    static = np.asarray(s.target.static_position)
    target_context = target.GetMyContextFromRoot(context)
    rig_context = rig.GetMyContextFromRoot(context)
    X_scheduled = rig.pose(0.2)
    context.SetTime(0.2)
    # Unfixed inputs: zero offsets.
    np.testing.assert_array_equal(target.GetOutputPort("p_W_target").Eval(target_context), static)
    X = rig.GetOutputPort("X_WCl").Eval(rig_context)
    np.testing.assert_array_equal(X.translation(), X_scheduled.translation())
    offset, rig_offset = np.array([0.05, -0.02, 0.1]), np.array([0.0, 0.03, -0.01])
    diagram.get_input_port(0).FixValue(context, offset)
    diagram.get_input_port(1).FixValue(context, rig_offset)
    np.testing.assert_allclose(target.GetOutputPort("p_W_target").Eval(target_context),
                               static + offset, atol=1e-15)
    X = rig.GetOutputPort("X_WCl").Eval(rig_context)
    np.testing.assert_allclose(X.translation(), X_scheduled.translation() + rig_offset,
                               atol=1e-15)
    np.testing.assert_array_equal(X.rotation().matrix(), X_scheduled.rotation().matrix())
    context.SetTime(0.7)  # occluded: the visible point is NaN (the cameras' invalid)
    assert np.isnan(target.GetOutputPort("p_W_target_visible").Eval(target_context)).all()


def test_only_the_slider_kind_adds_station_inputs():
    station = make_station(load_scenario("hri_sliders")).diagram
    names = {station.get_input_port(k).get_name() for k in range(station.num_input_ports())}
    assert names == {"tx90.torque_commanded", "target_offset_W", "rig_offset_W"}
    assert make_station(load_scenario("hri_target_lost")).diagram.num_input_ports() == 1


def test_rate_limit_bounds_the_step_and_arrives_exactly():
    step = interactive.rate_limited([0.0, 0.0, 0.0], [0.3, 0.4, 0.0], 0.1)
    np.testing.assert_allclose(step, [0.06, 0.08, 0.0])
    np.testing.assert_array_equal(interactive.rate_limited(step, [0.1, 0.1, 0.0], 0.1),
                                  [0.1, 0.1, 0.0])


def test_scripted_person_starts_at_rest():
    target, rig = interactive.scripted_offsets(0.0)
    assert not target.any() and not rig.any()
    np.testing.assert_allclose(interactive.scripted_offsets(2.5)[1], [0.04, 0.0, 0.0])


def test_the_loop_drives_the_station_and_logs_it():
    s = load_scenario("hri_sliders", ["duration_s=0.3", "controller.constraints.enabled=false"])
    goal_target, goal_rig = np.array([0.05, 0.0, 0.0]), np.array([0.0, 0.02, 0.0])
    result = interactive.run_interactive(s, None, duration_s=0.3, realtime_rate=0.0,
                                         offsets=lambda t: (goal_target, goal_rig))
    log = result.log
    assert result.sim_time_s == pytest.approx(0.3)
    static = np.asarray(s.target.static_position)
    # 0.5 m/s x 1/30 s = 16.7 mm per chunk: the 50 mm goal is reached in the third chunk.
    np.testing.assert_allclose(log["p_W_target"][-1], static + goal_target, atol=1e-12)
    first = log["p_W_target"][log["t"] < 1.0 / 30.0 - 1e-9]
    np.testing.assert_allclose(first[-1] - static, [0.5 / 30.0, 0.0, 0.0], atol=1e-12)
    p_rig = s.cameras.rig_poses[0].position
    np.testing.assert_allclose(log["X_WCl"][-1, 9:], np.add(p_rig, goal_rig), atol=1e-12)
    assert np.isfinite(log["tau_commanded"]).all()


def test_the_loop_refuses_a_scenario_without_sliders():
    with pytest.raises(ScenarioError, match="sliders"):
        interactive.run_interactive(load_scenario("hri_target_lost"), None, 0.1,
                                    interactive.scripted_offsets)
    with pytest.raises(ValueError, match="meshcat"):
        interactive.run_interactive(load_scenario("hri_sliders"), None, None,
                                    interactive.scripted_offsets)
