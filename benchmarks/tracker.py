"""Cost of the rendered cameras: rendering a stereo pair, and the blob tracker per image.

Scene: the default scenario's world (TX90 at its initial pose, table, the green cube on its
circle, the stereo rig), rendered by the two RgbdSensors of
``stereo_vs.systems.rendered_cameras`` at 640x480. For ``--frames`` camera periods the pair
is rendered (timed: both colour images, evaluated after the clock moved so nothing is
cached), then each marker is detected in each image with
:func:`stereo_vs.vision.blob_tracker.detect_blob`, timed ``--repeats`` times each:

- ``window``: with the prediction window around the previous frame's detection (what the
  tracker does while it tracks), and
- ``full_frame``: without a prediction (what it does when a marker was lost),

and the whole ``ColorBlobTracker`` update once per frame (both markers, both cameras, images
already rendered; from the second frame on it searches in windows). Target: tracker <= 1 ms
per image with its window (median). Provisional: 2 shared cores. Usage::

    python3 benchmarks/tracker.py [--frames 30] [--repeats 20]

writes ``benchmarks/results/tracker.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from stereo_vs import measurement
from stereo_vs import station as station_module
from stereo_vs.robot import tx90
from stereo_vs.scenario import Scenario
from stereo_vs.systems.rendered_cameras import add_rendered_cameras
from stereo_vs.systems.world_motion import RigMotion, TargetMotion
from stereo_vs.vision.blob_tracker import detect_blob

TARGET_WINDOW_MEDIAN_MS = 1.0


def build(scenario: Scenario):
    """The default world with rendered cameras: (diagram, tracker, left, right sensors)."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=scenario.robot.time_step)
    model = tx90.add_tx90(plant, X_WB=station_module.base_pose(scenario))
    station_module.add_table(plant, scenario.table)
    plant.Finalize()
    plant.SetDefaultPositions(model, np.radians(scenario.robot.q_initial_deg))
    rig = station_module.true_rig(scenario)
    target = builder.AddNamedSystem("target_motion", TargetMotion(scene_graph, scenario.target))
    rig_motion = builder.AddNamedSystem(
        "rig_motion", RigMotion(scene_graph, scenario.cameras, -rig.R_CrCl.T @ rig.p_CrCl))
    for system in (target, rig_motion):
        builder.Connect(system.GetOutputPort("geometry_pose"),
                        scene_graph.get_source_pose_port(system.source_id()))
    tracker = add_rendered_cameras(builder, scene_graph, rig_motion.frame_id(), rig,
                                   scenario.cameras)
    diagram = builder.Build()
    sensors = [diagram.GetSubsystemByName(f"cameras_{c}_rgbd") for c in measurement.CAMERAS]
    return diagram, tracker, sensors


def stats_ms(samples_s) -> dict:
    x = 1e3 * np.asarray(samples_s)
    return {"n": int(x.size), "median_ms": float(np.median(x)),
            "p90_ms": float(np.percentile(x, 90)), "max_ms": float(np.max(x))}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args(argv)

    scenario = Scenario()
    scenario.cameras.kind = "rendered"
    diagram, tracker, sensors = build(scenario)
    context = diagram.CreateDefaultContext()
    tracker_context = tracker.GetMyContextFromRoot(context)
    r = scenario.cameras.rendered
    colours = {m: (getattr(r, f"{m}_hsv_low"), getattr(r, f"{m}_hsv_high"))
               for m in measurement.MARKERS}
    gates = dict(min_area_px=r.min_area_px, max_area_px=r.max_area_px,
                 min_fill_ratio=r.min_fill_ratio)

    render_s, window_s, full_s, update_s = [], [], [], []
    first_render_s = None
    previous = {}
    valid_window = 0
    for k in range(args.frames):
        context.SetTime(k * scenario.cameras.period_s)
        start = time.perf_counter()
        images = [s.color_image_output_port().Eval(s.GetMyContextFromRoot(context)).data
                  for s in sensors]
        elapsed = time.perf_counter() - start
        if k == 0:
            first_render_s = elapsed  # includes VTK's start-up
        else:
            render_s.append(elapsed)
        for j, image in enumerate(images):
            for m, (low, high) in colours.items():
                full = None
                for _ in range(args.repeats):
                    start = time.perf_counter()
                    full = detect_blob(image, low, high, window_px=0, channels="RGBA", **gates)
                    full_s.append(time.perf_counter() - start)
                predicted = previous.get((m, j))
                if predicted is not None:
                    for _ in range(args.repeats):
                        start = time.perf_counter()
                        d = detect_blob(image, low, high, predicted_px=predicted,
                                        window_px=r.window_px, channels="RGBA", **gates)
                        window_s.append(time.perf_counter() - start)
                    valid_window += int(d.valid and d.in_window)
                previous[(m, j)] = full.pixel if full.valid else None
        # Images already rendered (cached): the tracker's own cost. Eval* results are cached
        # too, so once per frame; the state is written back so the next frame uses windows.
        start = time.perf_counter()
        update = tracker.EvalUniquePeriodicDiscreteUpdate(tracker_context)
        update_s.append(time.perf_counter() - start)
        tracker_context.SetDiscreteState(update)

    window = stats_ms(window_s)
    result = {
        "what": "rendered cameras: RgbdSensor stereo pair render, detect_blob per image "
                "(window / full frame), ColorBlobTracker update without rendering",
        "image_px": [scenario.cameras.left.width, scenario.cameras.left.height],
        "window_px": r.window_px,
        "target_window_median_ms": TARGET_WINDOW_MEDIAN_MS,
        "meets_target": bool(window["median_ms"] <= TARGET_WINDOW_MEDIAN_MS),
        "machine": {"python": platform.python_version(), "processor": platform.processor()},
        "provisional": "2 shared cores, other jobs running",
        "render_stereo_pair": stats_ms(render_s),
        "first_render_stereo_pair_ms": 1e3 * first_render_s,
        "detect_window_per_image": window,
        "detect_full_frame_per_image": stats_ms(full_s),
        "window_detections_valid_in_window": valid_window,
        "tracker_update_2_markers_2_cameras": stats_ms(update_s),
    }
    out = Path(__file__).parent / "results" / "tracker.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
