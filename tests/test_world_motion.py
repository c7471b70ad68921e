import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from stereo_vs import trajectories
from stereo_vs.scenario import load_scenario
from stereo_vs.systems.world_motion import RigMotion, TargetMotion


@pytest.fixture
def world():
    s = load_scenario("tx90_circle", ["target.occlusions=[[0.5, 1.0]]"])
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 1e-3)
    plant.Finalize()
    target = builder.AddSystem(TargetMotion(scene_graph, s.target, seed=s.seed))
    rig = builder.AddSystem(RigMotion(scene_graph, s.cameras, [0.3, 0.0, 0.0]))
    builder.Connect(target.GetOutputPort("geometry_pose"),
                    scene_graph.get_source_pose_port(target.source_id()))
    builder.Connect(rig.GetOutputPort("geometry_pose"),
                    scene_graph.get_source_pose_port(rig.source_id()))
    diagram = builder.Build()
    return s, diagram, target, rig, scene_graph


def test_target_follows_the_scenario_path_and_hides_when_occluded(world):
    s, diagram, target, _, _ = world
    context = diagram.CreateDefaultContext()
    c = s.target.circle
    for t, hidden in ((0.2, False), (0.7, True), (1.3, False)):
        context.SetTime(t)
        sub = target.GetMyContextFromRoot(context)
        p = target.GetOutputPort("p_W_target").Eval(sub)
        expected, _, _ = trajectories.circle(max(0.0, t - s.target.start_time_s), c.center,
                                             c.radius, c.omega, c.ramp_s)
        np.testing.assert_allclose(p, expected, atol=1e-12)
        visible = target.GetOutputPort("p_W_target_visible").Eval(sub)
        assert np.all(np.isnan(visible)) == hidden


def test_rig_pose_follows_the_schedule_and_reaches_scene_graph(world):
    s, diagram, _, rig, scene_graph = world
    context = diagram.CreateDefaultContext()
    for t in (0.0, 3.9, 4.0, 8.0):
        context.SetTime(t)
        X = rig.GetOutputPort("X_WCl").Eval(rig.GetMyContextFromRoot(context))
        pose = [p for p in s.cameras.rig_poses if p.time_s <= t][-1]
        np.testing.assert_allclose(X.translation(), pose.position, atol=1e-12)
        R = trajectories.look_at_rotation(pose.position, pose.look_at, pose.roll_deg)
        np.testing.assert_allclose(X.rotation().matrix(), R, atol=1e-12)
        query = scene_graph.get_query_output_port().Eval(
            scene_graph.GetMyContextFromRoot(context))
        X_WF = query.GetPoseInWorld(rig.frame_id())
        np.testing.assert_allclose(X_WF.translation(), pose.position, atol=1e-12)
