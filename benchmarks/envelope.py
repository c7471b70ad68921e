"""Issue 11's envelope: does the closed loop hold across realistic noise, calibration error,
latency, payload and rig placement? One row per case of the issue's "What must be shown",
each on seeds 1-3, 10 s, one knob at a time on ``tx90_circle`` unless the row names another
scenario; every number is ``stereo_vs.metrics.compute_metrics`` (docs/metrics.md).

Writes ``benchmarks/results/envelope.json`` and ``envelope.png`` (the table: each bound, its
worst value over the seeds, pass/fail). With ``--cases`` only those rows are run and merged
into the existing JSON (the other rows keep their earlier results, each with its own commit
and date), so the table can be filled in pieces on a shared machine. ``--quick`` (1 seed,
2 s: a smoke test, not a measurement) writes ``envelope_quick.json`` / ``envelope_quick.png``.

Run: ``python3 benchmarks/envelope.py`` (the whole table: about 90 runs of 10 s, several with
rendered cameras at ~0.03x real time; hours on 2 cores), ``--cases as_shipped,pixel_noise_1px``,
``--quick --cases ...``, ``--list``. One worker process per core (``--workers``).

Judgement rules for the issue's words:
- "never diverges" / "no divergence": no non-finite controller output and the task error
  never above ``DIVERGED_MM`` (the marker leaves the view well before that).
- "no restart without a rig move": orientation restarts <= the scenario's rig moves.
- "recovery after each rig move": ``recovery_time_s`` (the absolute 5 mm bound, held 0.5 s)
  and ``recovered``.
- ``paper_circle`` "commanded torque bounded": max |tau_commanded| of J1-J3 over the circle's
  own peak demand at that speed (``stereo_vs.analysis.circle.circle_demands``) <= 2.
- payload "adaptive vs not as in 5": per seed, the peak task error after the attach with
  ``adapt=false`` over the adaptive one >= 1.5, and the adaptive steady error lower; in the
  shipped configuration and with K1 = K2 = 0 (the paper's law the only compensation).
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
SEEDS = (1, 2, 3)
DURATION_S = 10.0
QUICK_SEEDS = (1,)
QUICK_DURATION_S = 2.0
DIVERGED_MM = 300.0
PEAK_RATIO = 1.5  # issue 11 item 5: adaptive at least 1.5x lower peak error after the attach

# Field by field: a section (cameras.left) cannot be set whole with --set.
VGA = [f"cameras.{side}.{key}={value}" for side in ("left", "right")
       for key, value in (("fx", 600.0), ("fy", 600.0), ("cx", 320.0), ("cy", 240.0),
                          ("width", 640), ("height", 480))] + [
    "cameras.baseline_m=0.3", "cameras.vergence_deg=0.0"]
NO_INTEGRAL = ["controller.gains.K1=[0, 0, 0]", "controller.gains.K2=[0, 0, 0]"]
NO_ADAPT = ["controller.gains.adapt=false"]

# Bounds: (metric, op, value); op "<=" / ">=" on numbers, "is" on booleans. A null metric
# fails its bound (undefined is not a pass).
CONVERGED = ("converged", "is", True)
NOT_DIVERGED = ("diverged", "is", False)


def _steady(mm):
    return ("steady_task_error_rms_mm", "<=", mm)


def case(name, knob, bounds, overrides=(), scenario="tx90_circle", duration_s=DURATION_S):
    return dict(name=name, knob=knob, scenario=scenario, overrides=list(overrides),
                bounds=[list(b) for b in bounds], duration_s=duration_s)


CASES = [
    case("as_shipped", "as shipped",
         [_steady(2.0), ("recovery_time_s", "<=", 0.5), ("recovered", "is", True)]),
    case("pixel_noise_1px", "cameras.pixel_noise_std_px=1.0",
         [CONVERGED, _steady(4.0), ("saturation_fraction", "<=", 0.10)],
         ["cameras.pixel_noise_std_px=1.0"]),
    case("pixel_noise_2px", "cameras.pixel_noise_std_px=2.0",
         [CONVERGED, _steady(8.0), NOT_DIVERGED], ["cameras.pixel_noise_std_px=2.0"]),
    *[case(f"focal_{tag}", f"focal_error_fraction={value}",
           [_steady(4.0), ("restarts_without_rig_move", "<=", 0)],
           [f"controller.knowledge.focal_error_fraction={value}"])
      for tag, value in (("plus30", 0.30), ("minus30", -0.30))],
    *[case(f"principal_point_{tag}", f"principal_point_offset_px={value}", [_steady(4.0)],
           [f"controller.knowledge.principal_point_offset_px={value}"])
      for tag, value in (("20_20", "[20, 20]"), ("m40_30", "[-40, 30]"))],
    case("baseline_20pct", "baseline_error_fraction=0.2", [_steady(4.0)],
         ["controller.knowledge.baseline_error_fraction=0.2"]),
    case("latency_25ms", "cameras.latency_s=0.025",
         [("orientation_estimate_error_deg", "<=", 0.5), _steady(4.0)],
         ["cameras.latency_s=0.025"]),
    case("period_60ms", "cameras.period_s=0.060", [_steady(5.0)], ["cameras.period_s=0.060"]),
    case("dropout_20pct", "cameras.dropout_probability=0.2", [_steady(4.0)],
         ["cameras.dropout_probability=0.2"]),
    *[case(f"prior_rotation_{deg}", f"prior_rotation_error_deg={deg}",
           [CONVERGED, NOT_DIVERGED, ("max_task_error_before_first_fit_mm", "<=", 150.0)],
           [f"controller.knowledge.prior_rotation_error_deg={deg}"])
      for deg in (60, 120, 180)],
    case("payload_5kg_start", "robot.payload_kg=5 (from the start)", [CONVERGED, _steady(4.0)],
         ["robot.payload_kg=5.0"]),
    case("payload_5kg_start_no_adapt", "payload 5 kg from the start, adapt=false", [],
         ["robot.payload_kg=5.0", *NO_ADAPT]),
    case("payload_attach_5s", "tx90_payload (5 kg gripped at 5 s)", [CONVERGED, _steady(4.0)],
         scenario="tx90_payload"),
    case("payload_attach_5s_no_adapt", "tx90_payload, adapt=false", [], NO_ADAPT,
         scenario="tx90_payload"),
    case("payload_attach_5s_law_only", "tx90_payload, K1 = K2 = 0", [], NO_INTEGRAL,
         scenario="tx90_payload"),
    case("payload_attach_5s_law_only_no_adapt", "tx90_payload, K1 = K2 = 0, adapt=false", [],
         [*NO_INTEGRAL, *NO_ADAPT], scenario="tx90_payload"),
    # The circle analysis says r = 0.3 m does not fit at w = 3.5 rad/s (J1 needs 1.39x its
    # limit): the bound is then a bounded lag (the numbers say how large), not a steady error.
    case("radius_0.3", "target.circle.radius=0.3",
         [NOT_DIVERGED, ("nan_detected", "is", False)], ["target.circle.radius=0.3"]),
    case("vga", "VGA 640x480, f = 600 px, 0.3 m baseline, no vergence", [CONVERGED, _steady(8.0)],
         VGA),
    case("rendered_5mp", "cameras.kind=rendered (5 MP)", [CONVERGED, _steady(5.0)],
         ["cameras.kind=rendered"]),
    case("rendered_vga", "cameras.kind=rendered, VGA", [CONVERGED, _steady(10.0)],
         ["cameras.kind=rendered", *VGA]),
    case("paper_circle", "paper_circle (w = 10 rad/s, limits lifted)",
         [("torque_over_demand", "<=", 2.0), ("peak_task_error_after_perturbation_mm", "<=", 60.0),
          ("recovery_time_s", "<=", 1.0), ("recovered", "is", True), _steady(5.0)],
         scenario="paper_circle"),
    # Person-held random paths on other seeds: track as well as on the shipped ones (6.5-8.8 mm
    # steady there); their own durations.
    case("hri_target_lost", "hri_target_lost", [_steady(10.0), ("resumed", "is", True)],
         scenario="hri_target_lost", duration_s=None),
    case("hri_move_rig", "hri_move_rig", [_steady(10.0), ("resumed", "is", True)],
         scenario="hri_move_rig", duration_s=None),
]
# (adaptive row, adapt=false row, the peak compared): after the attach, or over the whole run
# for a payload held from the start (tx90_circle's perturbations are its rig moves).
COMPARISONS = [
    ("payload_5kg_start", "payload_5kg_start_no_adapt", "max_task_error_mm"),
    ("payload_attach_5s", "payload_attach_5s_no_adapt", "peak_task_error_after_perturbation_mm"),
    ("payload_attach_5s_law_only", "payload_attach_5s_law_only_no_adapt",
     "peak_task_error_after_perturbation_mm"),
]
# What each run keeps of its metrics (the table's columns and the comparisons' inputs).
KEPT = ("steady_task_error_rms_mm", "estimation_error_rms_mm", "control_error_rms_mm",
        "max_task_error_mm", "peak_task_error_after_perturbation_mm", "recovery_time_s",
        "recovered", "settling_time_s", "max_task_error_before_first_fit_mm", "converged",
        "nan_detected", "saturation_fraction", "max_torque_fraction",
        "orientation_estimate_error_deg", "orientation_restarts", "time_in_hold_s", "resumed",
        "time_to_resume_s", "realtime_factor", "wall_time_s", "sim_time_s")


def _scenario(row, seed, duration_s):
    from stereo_vs.scenario import load_scenario

    sets = [*row["overrides"], f"seed={seed}"]
    if duration_s is not None:
        sets.append(f"duration_s={duration_s}")
    return load_scenario(row["scenario"], sets)


def circle_peak_demand(scenario) -> list[float]:
    """The circle's own peak torque demand on J1-J3 at the scenario's placement and w [N m]."""
    from stereo_vs.analysis.circle import circle_demands
    from stereo_vs.robot.tx90 import make_tx90_plant
    from stereo_vs.station import base_pose

    c = scenario.target.circle
    demand = circle_demands(make_tx90_plant(), base_pose(scenario),
                            np.radians(scenario.controller.q_wrist_deg), c.omega, c.radius,
                            c.center, num_points=200)
    return demand["peak_torque_Nm"][:3]


def run_one(row, seed, duration_s) -> dict:
    """One run of one row: the kept metrics plus the derived judgements (module docstring)."""
    from stereo_vs.metrics import compute_metrics
    from stereo_vs.simulation import run_scenario

    scenario = _scenario(row, seed, duration_s)
    result = run_scenario(scenario)
    m = compute_metrics(result.log, scenario, result.wall_time_s, result.sim_time_s)
    out = {k: m[k] for k in KEPT}
    out["seed"] = seed
    out["diverged"] = bool(m["nan_detected"] or m["max_task_error_mm"] is None
                           or m["max_task_error_mm"] > DIVERGED_MM)
    moves = len(scenario.cameras.rig_poses) - 1
    restarts = m["orientation_restarts"]
    out["restarts_without_rig_move"] = None if restarts is None else max(0, restarts - moves)
    tau = np.abs(np.asarray(result.log["tau_commanded"], float))[:, :3]
    out["max_abs_tau_commanded_Nm"] = [float(x) for x in np.max(tau, axis=0)]
    if scenario.target.kind == "circle" and scenario.robot.torque_limits_lifted:
        demand = circle_peak_demand(scenario)
        out["circle_peak_demand_Nm"] = demand
        out["torque_over_demand"] = float(max(a / d for a, d in
                                              zip(out["max_abs_tau_commanded_Nm"], demand,
                                                  strict=True)))
    return out


def _task(args):
    row, seed, duration_s = args
    start = time.perf_counter()
    try:
        out = run_one(row, seed, duration_s)
    except Exception as e:  # a run that cannot be built or crashes is a failed row, not a crash
        out = {"seed": seed, "error": f"{type(e).__name__}: {e}"}
    print(f"  {row['name']} seed {seed}: {time.perf_counter() - start:.0f} s wall", flush=True)
    return row["name"], out


def worst(op, bound, values):
    """The worst of the seeds' values for a bound (None if any is undefined); for a boolean
    bound, the bound itself only when every seed meets it."""
    if not values or any(v is None for v in values):
        return None
    if op == "<=":
        return max(values)
    if op == ">=":
        return min(values)
    return bound if all(v is bound for v in values) else (not bound)


def judge(op, value, bound) -> bool:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return False
    if op == "<=":
        return value <= bound
    if op == ">=":
        return value >= bound
    return value is bound


def summarise(row, runs) -> dict:
    """The row's bounds judged on the worst seed, and the seeds' spread of the main numbers."""
    bounds = []
    for key, op, bound in row["bounds"]:
        value = worst(op, bound, [r.get(key) for r in runs])
        bounds.append(dict(metric=key, op=op, bound=bound, worst=value,
                           passed=judge(op, value, bound)))
    errors = [r["error"] for r in runs if "error" in r]
    spread = {}
    for key in ("steady_task_error_rms_mm", "estimation_error_rms_mm", "control_error_rms_mm",
                "peak_task_error_after_perturbation_mm", "recovery_time_s", "settling_time_s",
                "max_task_error_before_first_fit_mm", "saturation_fraction", "max_task_error_mm"):
        values = [r.get(key) for r in runs if r.get(key) is not None]
        spread[key] = [min(values), max(values)] if values else None
    return dict(bounds=bounds, errors=errors, range_over_seeds=spread,
                passed=bool(not errors and all(b["passed"] for b in bounds)))


def compare(rows) -> list[dict]:
    """Adaptive vs adapt=false per seed (issue 11 item 5), where both rows have results."""
    out = []
    for adaptive, fixed, peak in COMPARISONS:
        if adaptive not in rows or fixed not in rows:
            continue
        a = {r["seed"]: r for r in rows[adaptive]["runs"] if "error" not in r}
        f = {r["seed"]: r for r in rows[fixed]["runs"] if "error" not in r}
        per_seed = []
        for seed in sorted(set(a) & set(f)):
            pa, pf = a[seed][peak], f[seed][peak]
            sa, sf = a[seed]["steady_task_error_rms_mm"], f[seed]["steady_task_error_rms_mm"]
            ratio = pf / pa if pa and pf is not None else None  # a zero peak: undefined
            per_seed.append(dict(seed=seed, peak_adaptive_mm=pa, peak_no_adapt_mm=pf,
                                 peak_ratio=ratio, steady_adaptive_mm=sa,
                                 steady_no_adapt_mm=sf,
                                 passed=bool(ratio is not None and ratio >= PEAK_RATIO
                                             and sa is not None and sf is not None
                                             and sa < sf)))
        out.append(dict(adaptive=adaptive, no_adapt=fixed, peak_metric=peak, per_seed=per_seed,
                        passed=bool(per_seed and all(s["passed"] for s in per_seed))))
    return out


def _fmt(value):
    if value is None:
        return "null"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)


def draw_table(result, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells, colours = [], []
    green, red, grey = "#c8e6c9", "#ffcdd2", "#eeeeee"
    for row in CASES:
        entry = result["rows"].get(row["name"])
        if entry is None:
            cells.append([row["name"], row["knob"], "", "", "not run"])
            colours.append([grey] * 5)
            continue
        s = entry["summary"]
        steady = s["range_over_seeds"]["steady_task_error_rms_mm"]
        steady_text = "steady " + ("null" if steady is None else
                                   f"{steady[0]:.2f}-{steady[1]:.2f} mm")
        if s["errors"]:
            cells.append([row["name"], row["knob"], "run failed", s["errors"][0][:40], "FAIL"])
            colours.append([grey] * 4 + [red])
        if not s["bounds"]:
            cells.append([row["name"], row["knob"], "(comparison row)", steady_text, "-"])
            colours.append([grey] * 5)
        for k, b in enumerate(s["bounds"]):
            cells.append([row["name"] if k == 0 else "", row["knob"] if k == 0 else "",
                          f"{b['metric']} {b['op']} {_fmt(b['bound'])}",
                          _fmt(b["worst"]) + (f"  ({steady_text})" if k == 0 else ""),
                          "PASS" if b["passed"] else "FAIL"])
            colours.append([grey] * 4 + [green if b["passed"] else red])
    for c in result["comparisons"]:
        ratios = ", ".join(_fmt(s["peak_ratio"]) for s in c["per_seed"])
        cells.append([c["adaptive"], "vs " + c["no_adapt"],
                      f"peak ratio >= {PEAK_RATIO}, steady lower", f"ratios {ratios}",
                      "PASS" if c["passed"] else "FAIL"])
        colours.append([grey] * 4 + [green if c["passed"] else red])
    height = 0.8 + 0.26 * len(cells)
    fig, ax = plt.subplots(figsize=(16, height))
    ax.axis("off")
    table = ax.table(cellText=cells, cellColours=colours,
                     colLabels=["case", "knob", "bound", "worst over seeds", "result"],
                     loc="upper center", cellLoc="left", colWidths=[0.2, 0.27, 0.27, 0.2, 0.06])
    table.auto_set_font_size(False)
    table.set_fontsize(7)
    table.scale(1.0, 1.3)
    ax.set_title(f"issue 11 envelope ({result['mode']}: seeds {result['seeds']}, "
                 f"{result['duration_s']} s; {result['date']}, {result['commit']})", fontsize=9)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True, cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1 seed, 2 s: a smoke test")
    parser.add_argument("--cases", help="comma-separated row names (default: every row)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--list", action="store_true", help="print the row names and exit")
    args = parser.parse_args(argv)
    if args.list:
        for row in CASES:
            print(f"{row['name']:40s} {row['knob']}")
        return 0
    names = [row["name"] for row in CASES]
    chosen = names if not args.cases else [n.strip() for n in args.cases.split(",") if n]
    unknown = sorted(set(chosen) - set(names))
    if unknown:
        print(f"unknown case(s) {unknown}; known: {', '.join(names)}", file=sys.stderr)
        return 2
    seeds = QUICK_SEEDS if args.quick else SEEDS
    duration = QUICK_DURATION_S if args.quick else DURATION_S
    rows = [row for row in CASES if row["name"] in chosen]
    tasks = [(row, seed, duration if row["duration_s"] is not None else
              (QUICK_DURATION_S if args.quick else None)) for row in rows for seed in seeds]
    print(f"{len(tasks)} runs on {args.workers} worker(s)", flush=True)
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        results = list(pool.map(_task, tasks))

    stem = "envelope_quick" if args.quick else "envelope"
    json_path = RESULTS / f"{stem}.json"
    RESULTS.mkdir(exist_ok=True)
    previous = {}
    if args.cases and json_path.exists():  # merge: the other rows keep their results
        previous = json.loads(json_path.read_text()).get("rows", {})
    now = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    commit = _commit()
    for row in rows:
        runs = [out for name, out in results if name == row["name"]]
        previous[row["name"]] = dict(row=row, runs=runs, summary=summarise(row, runs),
                                     date=now, commit=commit)
    result = dict(
        benchmark="envelope", issue=11, mode="quick" if args.quick else "full",
        seeds=list(seeds), duration_s=duration, date=now, commit=commit,
        provisional="2 shared cores; wall times are noisy, the metrics are not",
        judgement_rules=__doc__.split("Judgement rules for the issue's words:")[1].strip(),
        rows=previous, comparisons=compare(previous),
    )
    json_path.write_text(json.dumps(result, indent=1, allow_nan=False))
    draw_table(result, RESULTS / f"{stem}.png")
    for name in chosen:
        s = previous[name]["summary"]
        marks = "; ".join(f"{b['metric']} {b['op']} {_fmt(b['bound'])}: {_fmt(b['worst'])}"
                          for b in s["bounds"])
        print(f"{'PASS' if s['passed'] else 'FAIL'} {name}: {marks} {s['errors'] or ''}")
    for c in result["comparisons"]:
        print(f"{'PASS' if c['passed'] else 'FAIL'} {c['adaptive']} vs {c['no_adapt']}: "
              + ", ".join(f"seed {s['seed']} peak {_fmt(s['peak_adaptive_mm'])} vs "
                          f"{_fmt(s['peak_no_adapt_mm'])} mm, steady "
                          f"{_fmt(s['steady_adaptive_mm'])} vs {_fmt(s['steady_no_adapt_mm'])} mm"
                          for s in c["per_seed"]))
    print(f"wrote {json_path} and {stem}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
