"""Closed-loop tuning of ``tx90_circle``: what limits the task error, and the sweep behind the
gains, estimation parameters and camera setup in ``diagrams/tx90_circle.yaml``.

Writes ``benchmarks/results/tuning.json`` (each stage replaces its own key, others are kept).

Stages (``--stage``, default ``all``):

``diagnose``
    An error budget on short runs (``--short-s``, default 3 s; window from 1.5 s on), for
    the previous setup (640x480, f = 600 px, 0.3 m baseline at 1.7 m, schema-default gains)
    and for the tuned YAML, each with single factors removed (pixel noise, calibration and
    model errors, target-filter lag). A monitor samples the controller's internal signals
    every 1 ms and splits the true task error ``e = p_ee - p_target`` (camera Cl axes: x, y
    lateral, z depth) into
    ``ctrl``: what the controller sees, ``p_Cl_ee_hat - p_Cl_target_hat`` (its loop error);
    ``tgt_est`` / ``ee_est``: each EKF against the *perceived* truth, i.e. the true point
    projected noise-free with the true rig and triangulated with the controller's coarse
    rig (so calibration error common to both markers is not counted as estimation error);
    ``rel``: the relative estimation error ``ee_est - tgt_est``. ``e`` = ``ctrl - rel`` plus
    the (sub-mm) distortion of the coarse map. Also the tick-to-tick torque change and the
    fraction of saturated ticks per servoed joint.
``sweep``
    Coordinate search from the YAML: each parameter in turn over a short list of values,
    keeping the best (objective: task RMS on the short run plus a saturation penalty).
``recovery``
    Estimation and supervisor options on full runs, per rig move: the peak error and the
    time until the error stays within 2x the RMS before the first move.
``candidates``
    Full-run checks of gain and estimation choices near the swept optimum, over seeds 1-3
    (the sweep's short runs see neither rig move).
``patches``
    Code changes this tuning may not make, measured by monkeypatching one run each: the
    end-effector EKF's position random walk, and the plant's own effort limits (the URDF's
    ``effort``, which a discrete MultibodyPlant clamps the actuation to even when
    ``robot.torque_limits_lifted`` is set).
``final``
    Full runs of ``tx90_circle`` and ``paper_circle`` (``stereo_vs.metrics.compute_metrics``).

Run: ``python3 benchmarks/tuning.py --stage final`` (two 10 s runs, about a minute on a free
core); ``--stage all`` takes about 25 minutes with 2 workers. Timings are provisional (shared
machine); the metrics are deterministic (every random draw is seeded by the scenario).
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
OUTPUT = RESULTS / "tuning.json"
SCENARIO = "tx90_circle"
SERVO_TORQUE_LIMIT = np.array([318.0, 325.0, 76.0])  # tx90.TORQUE_LIMIT[:3] [N m]

# The setup before this tuning, as overrides on the tuned YAML (schema-default gains and
# estimation, 640x480 cameras with f = 600 px and a 0.3 m baseline, rig at ~1.7 m).
_OLD_CAMERA = [
    f"cameras.{side}.{key}={value}"
    for side in ("left", "right")
    for key, value in (("fx", 600), ("fy", 600), ("cx", 320), ("cy", 240), ("width", 640),
                       ("height", 480))
]
PREVIOUS_SETUP = _OLD_CAMERA + [
    "cameras.baseline_m=0.3",
    "cameras.vergence_deg=0.0",
    "cameras.rig_poses=[{time_s: 0.0, position: [1.4, -1.6, 1.0], look_at: [0.0, -0.8, 0.5]},"
    " {time_s: 4.0, position: [1.45, -1.35, 1.05], look_at: [0.0, -0.85, 0.45], roll_deg: 4.0},"
    " {time_s: 7.0, position: [1.25, -1.85, 0.95], look_at: [0.05, -0.75, 0.55],"
    " roll_deg: -3.0}]",
    "controller.gains.Kp=[12,12,12]",
    "controller.gains.K1=[4,4,4]",
    "controller.gains.K2=[2,2,2]",
    "controller.gains.Kd=[400,400,120]",
    "controller.gains.kappa=20",
    "controller.gains.mu=0.05",
    "controller.estimation.ekf_q_jerk=50",
    "controller.estimation.ekf_pixel_std_px=0.5",
    "controller.estimation.orientation_min_spread_m=0.05",
    "controller.estimation.orientation_jumps_to_restart=3",
]
NOISE_FREE = ["cameras.pixel_noise_std_px=0"]
PERFECT_KNOWLEDGE = [
    "controller.knowledge.focal_error_fraction=0",
    "controller.knowledge.principal_point_offset_px=[0,0]",
    "controller.knowledge.prior_rotation_error_deg=0",
    "controller.knowledge.mass_scale=1.0",
]

# (name, overrides): the error budget. Each is run on the previous and on the tuned setup.
FACTORS = [
    ("as configured", []),
    ("noise-free pixels", NOISE_FREE),
    ("perfect knowledge", PERFECT_KNOWLEDGE),
    ("noise-free, perfect knowledge", NOISE_FREE + PERFECT_KNOWLEDGE),
    ("noise-free, perfect knowledge, no Coulomb friction",
     NOISE_FREE + PERFECT_KNOWLEDGE + ["robot.coulomb_friction=false"]),
    ("noise-free, perfect knowledge, q_jerk x10",
     NOISE_FREE + PERFECT_KNOWLEDGE + ["controller.estimation.ekf_q_jerk={q10}"]),
    ("noise-free, perfect knowledge, q_jerk x100",
     NOISE_FREE + PERFECT_KNOWLEDGE + ["controller.estimation.ekf_q_jerk={q100}"]),
    ("no acceleration feed-forward", ["controller.gains.desired_acceleration_feedforward=false"]),
    ("no adaptation", ["controller.gains.adapt=false"]),
    ("true masses", ["controller.knowledge.mass_scale=1.0"]),
]

# Coordinate search: (dotted key, candidate values as YAML text). Order matters: the
# estimation first (it sets the noise the gains see), then the visual loop, then Kd.
SWEEP = [
    ("controller.estimation.ekf_q_jerk", ["50", "150", "500", "1500"]),
    ("controller.estimation.ekf_pixel_std_px", ["0.3", "0.5", "1.0"]),
    ("controller.gains.Kp", ["[12,12,12]", "[20,20,20]", "[30,30,30]", "[45,45,45]"]),
    ("controller.gains.K1", ["[4,4,4]", "[8,8,8]", "[15,15,15]", "[25,25,25]"]),
    ("controller.gains.K2", ["[0,0,0]", "[2,2,2]", "[10,10,10]"]),
    ("controller.gains.Kd", ["[250,250,80]", "[400,400,120]", "[700,700,200]"]),
    ("controller.gains.kappa", ["10", "20", "50"]),
]
SATURATION_PENALTY_MM = 20.0  # objective += this x (saturated fraction of ticks above 5 %)

# Through both rig moves (t = 4 s and 7 s): (label, overrides). At a move both EKFs gate the
# jumped pixels and re-initialise after ``max_consecutive_rejections`` (both at once only if
# neither accepts a jumped measurement meanwhile); the orientation estimator restarts its
# window, and until its new fit the end-effector EKF predicts with the stale R_ClB.
RECOVERY = [
    ("previous estimation", ["controller.estimation.ekf_gate_probability=0.999",
                             "controller.estimation.orientation_min_spread_m=0.05"]),
    ("as configured", []),
    ("gate 0.999", ["controller.estimation.ekf_gate_probability=0.999"]),
    ("min spread 0.05 m", ["controller.estimation.orientation_min_spread_m=0.05"]),
    ("min spread 0.01 m", ["controller.estimation.orientation_min_spread_m=0.01"]),
    ("jumps to restart 2", ["controller.estimation.orientation_jumps_to_restart=2"]),
    ("K1 4", ["controller.gains.K1=[4,4,4]"]),
    ("hold on rig moved", ["controller.supervisor.hold_on_rig_moved=true"]),
]


# Full-run candidates around the swept optimum (the sweep's short runs see neither rig move).
CANDIDATES = [
    ("as configured", []),
    ("K1 2", ["controller.gains.K1=[2,2,2]"]),
    ("Kp 45", ["controller.gains.Kp=[45,45,45]"]),
    ("K2 0", ["controller.gains.K2=[0,0,0]"]),
] + [
    (f"min spread {spread} m, seed {seed}",
     [f"controller.estimation.orientation_min_spread_m={spread}", f"seed={seed}"])
    for seed in (1, 2, 3)
    for spread in (0.01, 0.02, 0.05)
] + [
    (f"K1 {k1}, seed {seed}", [f"controller.gains.K1=[{k1},{k1},{k1}]", f"seed={seed}"])
    for seed in (1, 2, 3)
    for k1 in (4, 8)
] + [
    # A second sweep pass from the tuned YAML prefers these on the short run (2.65 mm): a
    # larger EKF pixel std lets jumped frames through the gate at a rig move (seed 1).
    (f"pixel std 1.0 px, Kp 45, seed {seed}",
     ["controller.estimation.ekf_pixel_std_px=1.0", "controller.gains.Kp=[45,45,45]",
      f"seed={seed}"])
    for seed in (1, 2, 3)
] + [
    (f"no acceleration feed-forward, seed {seed}",
     ["controller.gains.desired_acceleration_feedforward=false", f"seed={seed}"])
    for seed in (1, 2, 3)
]


def _scenario(overrides, duration_s=None):
    from stereo_vs.scenario import load_scenario

    scenario = load_scenario(SCENARIO, list(overrides))
    if duration_s is not None:
        scenario.duration_s = float(duration_s)
    return scenario


def _perceived_p_Cl(scenario, X_WCl, p_W):
    """True points -> noise-free true projection -> the controller's coarse triangulation."""
    from stereo_vs.controller import estimated_rig
    from stereo_vs.station import true_rig
    from stereo_vs.vision.projection import project_points
    from stereo_vs.vision.triangulation import triangulate_stereo

    R_WCl, p_WCl = X_WCl[:, :9].reshape(-1, 3, 3), X_WCl[:, 9:]
    p_Cl = np.einsum("nji,nj->ni", R_WCl, p_W - p_WCl)
    rig_true, rig_hat = true_rig(scenario), estimated_rig(scenario)
    uv_left, _ = project_points(rig_true.left, p_Cl)
    uv_right, _ = project_points(rig_true.right, p_Cl @ np.asarray(rig_true.R_CrCl).T
                                 + rig_true.p_CrCl)
    return triangulate_stereo(rig_hat, uv_left, uv_right).p_Cl


_PROBES = {
    "p_Cl_target": ("estimator_target", "p_Cl"),
    "p_Cl_end_effector": ("estimator_end_effector", "p_Cl"),
}
_STATION_PROBES = {
    "p_W_target": "truth.p_W_target",
    "p_W_end_effector": "truth.p_W_end_effector",
    "X_WCl": "truth.X_WCl",
}


def probe_run(overrides, duration_s, window_start_s=1.5) -> dict:
    """A short run with a 1 ms monitor on the EKFs, the truth and the torque; the budget."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import EventStatus

    from stereo_vs.simulation import build_simulation

    # The probes read the EKFs' own systems: the diagram build (same torques as fused).
    scenario = _scenario([*overrides, "controller.build=diagram"], duration_s)
    sim = build_simulation(scenario)
    simulator = Simulator(sim.diagram)
    controller, station = sim.controller.diagram, sim.station.diagram
    probes = {k: (controller.GetSubsystemByName(s), p) for k, (s, p) in _PROBES.items()}
    torque_port = controller.GetOutputPort("tx90.torque_commanded")
    samples = {k: [] for k in ("t", "tau", *_PROBES, *_STATION_PROBES)}

    def monitor(root):
        t = root.get_time()
        if samples["t"] and t - samples["t"][-1] < 0.5e-3:  # one sample per 1 ms tick
            return EventStatus.Succeeded()
        samples["t"].append(t)
        for key, (system, port) in probes.items():
            context = system.GetMyContextFromRoot(root)
            samples[key].append(system.GetOutputPort(port).Eval(context).copy())
        station_context = station.GetMyContextFromRoot(root)
        for key, port in _STATION_PROBES.items():
            # X_WCl is the 12-vector of the log: R_WCl row-major (9), p_WCl (3).
            samples[key].append(np.array(station.GetOutputPort(port).Eval(station_context)))
        tau = torque_port.Eval(controller.GetMyContextFromRoot(root))
        samples["tau"].append(np.array(tau[:3], float))
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(scenario.duration_s)
    wall = time.perf_counter() - start
    r = {k: np.asarray(v, float) for k, v in samples.items()}
    return dict(error_budget(scenario, r, window_start_s), wall_time_s=wall)


def error_budget(scenario, r, window_start_s) -> dict:
    """The decomposition described in the module docstring, RMS over the window [mm]."""
    window = r["t"] >= window_start_s
    R_WCl = r["X_WCl"][:, :9].reshape(-1, 3, 3)
    e_true = 1e3 * np.einsum("nji,nj->ni", R_WCl, r["p_W_end_effector"] - r["p_W_target"])
    perceived_target = _perceived_p_Cl(scenario, r["X_WCl"], r["p_W_target"])
    perceived_ee = _perceived_p_Cl(scenario, r["X_WCl"], r["p_W_end_effector"])
    ctrl = 1e3 * (r["p_Cl_end_effector"] - r["p_Cl_target"])
    tgt = 1e3 * (r["p_Cl_target"] - perceived_target)
    ee = 1e3 * (r["p_Cl_end_effector"] - perceived_ee)

    def rms_norm(x):
        return float(np.sqrt(np.mean(np.sum(x[window] ** 2, axis=1))))

    def rms_axes(x):
        return np.sqrt(np.mean(x[window] ** 2, axis=0)).round(3).tolist()

    tau = r["tau"]
    dtau = np.diff(tau, axis=0)[window[1:]]
    saturated = np.abs(tau[window]) >= SERVO_TORQUE_LIMIT - 1e-9
    return {
        "task_rms_mm": rms_norm(e_true), "task_rms_xyz_Cl_mm": rms_axes(e_true),
        "ctrl_rms_mm": rms_norm(ctrl), "ctrl_rms_xyz_Cl_mm": rms_axes(ctrl),
        "tgt_est_rms_mm": rms_norm(tgt), "tgt_est_rms_xyz_Cl_mm": rms_axes(tgt),
        "ee_est_rms_mm": rms_norm(ee), "ee_est_rms_xyz_Cl_mm": rms_axes(ee),
        "rel_est_rms_mm": rms_norm(ee - tgt),
        "torque_change_per_tick_rms_Nm": np.sqrt(np.mean(dtau**2, axis=0)).round(2).tolist(),
        "saturated_fraction_per_joint": saturated.mean(axis=0).round(4).tolist(),
        "saturated_fraction_any": float(saturated.any(axis=1).mean()),
        "window_s": [window_start_s, float(r["t"][-1])],
    }


def full_run(overrides, name=SCENARIO, duration_s=None, keep_error=False) -> dict:
    """One run of a bundled scenario; ``compute_metrics`` plus per-segment task RMS."""
    from stereo_vs.metrics import compute_metrics, task_error_vectors_mm
    from stereo_vs.scenario import load_scenario, perturbation_times
    from stereo_vs.simulation import run_scenario

    scenario = load_scenario(name, list(overrides))
    if duration_s is not None:
        scenario.duration_s = float(duration_s)
    result = run_scenario(scenario)
    metrics = compute_metrics(result.log, scenario, result.wall_time_s)
    t = result.log["t"]
    e = np.linalg.norm(task_error_vectors_mm(result.log), axis=1)
    edges = [1.5, *perturbation_times(scenario), scenario.duration_s + 1e-9]
    segments = {}
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        mask = (t >= a) & (t < b)
        if mask.any():
            segments[f"{a:g}-{min(b, scenario.duration_s):g}s"] = float(
                np.sqrt(np.mean(e[mask] ** 2)))
    out = {"metrics": metrics, "task_rms_mm_by_segment": segments}
    if keep_error:
        out.update(t=t, task_error_mm=e)
    return out


def _objective(budget: dict) -> float:
    excess = max(0.0, budget["saturated_fraction_any"] - 0.05)
    return budget["task_rms_mm"] + SATURATION_PENALTY_MM * excess


def _map(function, argument_lists, workers):
    if workers <= 1:
        return [function(*a) for a in argument_lists]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(function, *zip(*argument_lists, strict=True)))


def stage_diagnose(args) -> dict:
    tuned_q = _scenario([]).controller.estimation.ekf_q_jerk
    jobs, names = [], []
    for setup_name, setup in (("previous", PREVIOUS_SETUP), ("tuned", [])):
        q = 50.0 if setup_name == "previous" else tuned_q
        for name, overrides in FACTORS:
            filled = [o.format(q10=10 * q, q100=100 * q) for o in overrides]
            jobs.append((setup + filled, args.short_s))
            names.append((setup_name, name))
    results = _map(probe_run, jobs, args.workers)
    out = {"previous": {}, "tuned": {}}
    for (setup_name, name), budget in zip(names, results, strict=True):
        out[setup_name][name] = budget
        print(f"{setup_name:8s} {name:52s} task {budget['task_rms_mm']:6.2f} mm "
              f"ctrl {budget['ctrl_rms_mm']:6.2f} tgt {budget['tgt_est_rms_mm']:5.2f} "
              f"ee {budget['ee_est_rms_mm']:5.2f} sat {budget['saturated_fraction_any']:.3f}")
    return out


def stage_sweep(args) -> dict:
    """Coordinate search; every evaluation is recorded."""
    current: dict[str, str] = {}
    history = []
    best = None
    for _ in range(args.passes):
        for key, values in SWEEP:
            jobs = [([f"{k}={v}" for k, v in {**current, key: value}.items()], args.short_s)
                    for value in values]
            budgets = _map(probe_run, jobs, args.workers)
            scores = [_objective(b) for b in budgets]
            for value, budget, score in zip(values, budgets, scores, strict=True):
                history.append({"overrides": {**current, key: value}, "objective": score,
                                "task_rms_mm": budget["task_rms_mm"],
                                "saturated_fraction_any": budget["saturated_fraction_any"]})
                print(f"{key}={value:14s} objective {score:6.2f} task "
                      f"{budget['task_rms_mm']:6.2f} sat {budget['saturated_fraction_any']:.3f}")
            k = int(np.argmin(scores))
            current[key] = values[k]
            best = {"overrides": dict(current), "objective": scores[k], "budget": budgets[k]}
    return {"best": best, "evaluations": history, "objective": (
        f"task RMS over t >= 1.5 s of a {args.short_s:g} s run + {SATURATION_PENALTY_MM:g} mm"
        " x (fraction of ticks with a saturated servo joint above 0.05)")}


def move_recovery(result: dict, moves_s=(4.0, 7.0)) -> dict:
    """Per rig move: the peak, and the time until the error stays within 2x the RMS before
    the first move (over [1.5 s, first move)) up to the next move or the end (None: never)."""
    t, e = result["t"], result["task_error_mm"]
    threshold = 2.0 * float(np.sqrt(np.mean(e[(t >= 1.5) & (t < moves_s[0])] ** 2)))
    out = {"threshold_mm": threshold, "moves": []}
    for k, start in enumerate(moves_s):
        end = moves_s[k + 1] if k + 1 < len(moves_s) else np.inf
        segment = np.flatnonzero((t >= start) & (t < end))
        outside = segment[e[segment] > threshold]
        if not outside.size:
            settled = 0.0
        elif outside[-1] == segment[-1]:
            settled = None
        else:
            settled = float(t[outside[-1] + 1] - start)
        out["moves"].append({"time_s": start, "peak_mm": float(e[segment].max()),
                             "recovery_time_s": settled})
    return out


def stage_recovery(args, table=RECOVERY) -> dict:
    jobs = [(overrides, SCENARIO, None, True) for _, overrides in table]
    results = _map(full_run, jobs, args.workers)
    return {label: _summarise(label, result, overrides=overrides)
            for (label, overrides), result in zip(table, results, strict=True)}


def _summarise(label, result, **extra) -> dict:
    """Rig-move recovery, steady error, saturation and segment RMS of one full run; printed."""
    m = result["metrics"]
    summary = dict(move_recovery(result), **extra,
                   steady_task_error_rms_mm=m["steady_task_error_rms_mm"],
                   saturation_fraction=m["saturation_fraction"],
                   max_torque_fraction=m["max_torque_fraction"],
                   task_rms_mm_by_segment=result["task_rms_mm_by_segment"])
    moves = " | ".join(f"peak {v['peak_mm']:6.1f} mm rec {v['recovery_time_s']}"
                       for v in summary["moves"])
    segments = {k: round(v, 2) for k, v in result["task_rms_mm_by_segment"].items()}
    print(f"{label:40s} {moves} | steady {m['steady_task_error_rms_mm']:.2f} mm "
          f"sat {m['saturation_fraction']:.3f} | {segments}")
    return summary


def stage_final(args) -> dict:
    results = _map(full_run, [([], SCENARIO), ([], "paper_circle")], args.workers)
    out = {}
    for name, result in zip((SCENARIO, "paper_circle"), results, strict=True):
        out[name] = result
        m = result["metrics"]
        print(f"{name}: steady {m['steady_task_error_rms_mm']:.2f} mm, recovery "
              f"{m['recovery_time_s']} s, saturation {m['saturation_fraction']}, "
              f"max torque fraction {m['max_torque_fraction']:.2f}")
    return out


def _encoder_random_walk(value):
    """Patch: the end-effector EKF's position-offset random walk [m^2/s] (EncoderModel)."""
    from stereo_vs.control import ekf

    original = ekf.EncoderModel

    def apply():
        ekf.EncoderModel = lambda: original(position_random_walk=value)

    def restore():
        ekf.EncoderModel = original

    return apply, restore


def _plant_effort_limit(value):
    """Patch: the simulated plant's JointActuator effort limits (the URDF's ``effort``) set to
    ``value``. A discrete MultibodyPlant clamps its actuation input to them, so
    ``robot.torque_limits_lifted`` (which lifts only the drive model and the controller's
    clip) does not lift the plant's own limit."""
    from stereo_vs.robot import tx90

    original = tx90.add_tx90

    def add_tx90_unlimited(plant, *a, **kw):
        model = original(plant, *a, **kw)
        for index in plant.GetJointActuatorIndices():  # (the per-model overload needs Finalize)
            actuator = plant.get_mutable_joint_actuator(index)
            if actuator.joint().model_instance() == model:
                actuator.set_effort_limit(value)
        return model

    def apply():
        tx90.add_tx90 = add_tx90_unlimited

    def restore():
        tx90.add_tx90 = original

    return apply, restore


# Code changes this tuning cannot make (stereo_vs/control, stereo_vs/systems, the station
# belong to others), measured by monkeypatching a worker process for one run:
# (label, patch, value, scenario).
PATCHES = [
    ("EncoderModel.position_random_walk 1e-3", _encoder_random_walk, 1e-3, SCENARIO),
    ("EncoderModel.position_random_walk 1e-2", _encoder_random_walk, 1e-2, SCENARIO),
    ("paper_circle, plant effort limits lifted", _plant_effort_limit, np.inf, "paper_circle"),
    ("paper_circle, plant effort limits lifted, EncoderModel.position_random_walk 1e-3",
     None, None, "paper_circle"),
]


def patched_full_run(patch_index, overrides) -> dict:
    _, patch, value, name = PATCHES[patch_index]
    if patch is None:  # both patches
        patches = [_plant_effort_limit(np.inf), _encoder_random_walk(1e-3)]
    else:
        patches = [patch(value)]
    for apply, _ in patches:
        apply()
    try:
        return full_run(overrides, name, None, True)
    finally:
        for _, restore in patches:
            restore()


def stage_patches(args) -> dict:
    results = _map(patched_full_run, [(k, []) for k in range(len(PATCHES))], args.workers)
    return {label: _summarise(label, result, patch_value=str(value))
            for (label, _, value, _), result in zip(PATCHES, results, strict=True)}


def stage_candidates(args) -> dict:
    return stage_recovery(args, CANDIDATES)


STAGES = {"diagnose": stage_diagnose, "sweep": stage_sweep, "recovery": stage_recovery,
          "candidates": stage_candidates, "patches": stage_patches, "final": stage_final}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stage", choices=[*STAGES, "all"], default="all")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--short-s", type=float, default=3.0, help="short-run duration [s]")
    parser.add_argument("--passes", type=int, default=1, help="coordinate-search passes")
    args = parser.parse_args()
    RESULTS.mkdir(exist_ok=True)
    report = json.loads(OUTPUT.read_text()) if OUTPUT.exists() else {}
    for name in (STAGES if args.stage == "all" else [args.stage]):
        start = time.perf_counter()
        report[name] = STAGES[name](args)
        report[name + "_wall_time_s"] = time.perf_counter() - start
        OUTPUT.write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {OUTPUT}")


if __name__ == "__main__":
    main()
