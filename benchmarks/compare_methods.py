"""The paper's method against the classical ones, through the sweep engine (issue 10, item 4).

    python3 benchmarks/compare_methods.py [--workers 2] [--out DIR] [--quick | --full]
    python3 benchmarks/compare_methods.py --report-only      # docs from the existing sweeps

Every method (``controller.method``: paper, stacked_ibvs, pbvs, broyden, paper_kinematic),
each with ``controller.orientation`` prior and online, with ONE gain set per method (the
shipped one, chosen once on the nominal case: docs/tuning.md), on:

- ``tx90_circle``, one knob at a time around the nominal case (pixel noise 0.3 px, focal
  error 0, principal-point error 0, prior R_ClB 10 deg off, latency 0): pixel noise 1, 2 px;
  focal error 15, 30 %; principal point offset (20, 20), (40, 40) px; prior rotation error 45,
  90 deg; latency 25 ms; and the headline condition (1 px, 15 %, (20, 20) px, 45 deg together);
  seeds 1-3. To keep the runs short, the first rig move (tx90_circle's second pose) comes at
  ``RIG_MOVE_S`` instead of 4 s and each run lasts ``CIRCLE_DURATION_S``; its steady error is
  the RMS over the last ``CIRCLE_WINDOW_S`` (from 1 s after the move: the online estimator's
  refit, about 1.1 s, is mostly over, and a kept prior is now off by another angle than the
  one set: ``orientation_estimate_error_deg`` says by how much);

  every method and orientation with seeds 1-3 on the headline and the nominal case; on the
  one-knob conditions seed 1 only and without paper_kinematic (``Plan.knob_methods``);
- a static-target reach (Remark 3, "no local minima") from ``REACH_STARTS`` seeded random
  start postures (:func:`reach_starts`), every method with an image Jacobian (pbvs has none:
  J = I) with the prior R_ClB (10 deg off; with ``online`` the start-up identification would
  move the arm from its start first), the rig fixed, ``REACH_DURATION_S`` each. A run
  "stops short" when its final task error is above ``SHORT_MM`` (the scenario's converged
  bound) although it ran to the end without a non-finite value; it is "unsettled" when the
  RMS task error over its last ``REACH_WINDOW_S`` is above ``SHORT_MM`` (it may still have
  been approaching).

Success of a case is the sweep's (:func:`stereo_vs.sweep.engine.success`): converged (steady
RMS below 10 mm), no non-finite value, no contact. Writes ``benchmarks/results/
compare_methods.json`` (the tables, the gains, the settings) and ``.parquet`` (every row),
and GENERATES ``docs/benchmarks.md`` with its PNGs beside it (``docs/benchmarks_*.png``).
Budget: a 4 s circle case costs about 12 s of CPU, a 1.5 s reach case about 5 s; on the shared
2-core machine (load 6-9, the runs at nice 5) a case took about 3x its CPU time in wall, so
the full run (194 cases) takes about an hour on 2 workers; the full grid (every method, 3
seeds on every condition, both orientations in the reach: 530 cases) would take about
2.5 hours. The sweeps themselves go to ``--out`` (resumable: a rerun runs only the missing
cases; after a change of the code, use a new folder). ``--quick``: 2 methods, 1 seed, short
runs, into a temporary folder unless ``--out`` / ``--docs`` are given (a smoke test).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stereo_vs.control.classical_step import METHODS  # noqa: E402

ORIENTATIONS = ("prior", "online")
BASE = "tx90_circle"
SEEDS = (1, 2, 3)
RIG_MOVE_S = 2.5  # tx90_circle's first rig move, advanced from 4 s (the runs are shorter)
CIRCLE_DURATION_S = 4.0
CIRCLE_WINDOW_S = 0.5
REACH_STARTS = 20
REACH_SEED = 7  # the start postures' generator
REACH_DURATION_S = 1.5
REACH_WINDOW_S = 0.5
SHORT_MM = 10.0
#: The start postures' J1-J3 box [deg] (low, high).
REACH_BOX_DEG = ((-38.2, 7.3, 90.0), (21.8, 47.3, 130.0))
TIMEOUT_S = 900.0
STEADY = "steady_task_error_rms_mm"

NOISE = "cameras.pixel_noise_std_px"
FOCAL = "controller.knowledge.focal_error_fraction"
PP = "controller.knowledge.principal_point_offset_px"
PRIOR = "controller.knowledge.prior_rotation_error_deg"
LATENCY = "cameras.latency_s"

#: The nominal case: the first value of every knob.
NOMINAL = {NOISE: 0.3, FOCAL: 0.0, PP: "[0.0, 0.0]", PRIOR: 10.0, LATENCY: 0.0}


@dataclasses.dataclass(frozen=True)
class Knob:
    key: str
    label: str  # the column header
    values: tuple  # spec values (the first one nominal)
    shown: tuple  # as the tables print them


KNOBS = (
    Knob(NOISE, "pixel noise [px]", (0.3, 1.0, 2.0), ("0.3", "1", "2")),
    Knob(FOCAL, "focal error", (0.0, 0.15, 0.30), ("0 %", "15 %", "30 %")),
    Knob(PP, "principal point offset [px]", ("[0.0, 0.0]", "[20.0, 20.0]", "[40.0, 40.0]"),
         ("(0, 0)", "(20, 20)", "(40, 40)")),
    Knob(PRIOR, "prior R_ClB error [deg]", (10.0, 45.0, 90.0), ("10", "45", "90")),
    Knob(LATENCY, "latency [ms]", (0.0, 0.025), ("0", "25")),
)
#: The headline condition: 1 px, 15 % focal, (20, 20) px, 45 deg together.
HEADLINE = {NOISE: 1.0, FOCAL: 0.15, PP: "[20.0, 20.0]", PRIOR: 45.0, LATENCY: 0.0}


@dataclasses.dataclass(frozen=True)
class Plan:
    """What runs: the full comparison, or the ``--quick`` smoke test."""

    methods: tuple = METHODS
    orientations: tuple = ORIENTATIONS
    seeds: tuple = SEEDS  # the headline and the nominal case
    # The one-knob conditions (the budget: module docstring), seed 1, without stacked_ibvs and
    # paper_kinematic: both servo functions of the same EKF points as pbvs (for one
    # triangulated point the stacked interaction matrix maps exactly onto the 3D error), and
    # their loops coincide with pbvs's within 0.1 mm (docs/tuning.md; the headline and
    # nominal rows show it again).
    knob_methods: tuple = ("paper", "pbvs", "broyden")
    knob_seeds: tuple = (1,)
    reach_orientations: tuple = ("prior",)  # no start-up identification moving the start
    # Remark 3 is about the image Jacobian: pbvs has none (J = I), so no local minimum.
    reach_methods: tuple = ("paper", "stacked_ibvs", "broyden", "paper_kinematic")
    circle_duration_s: float = CIRCLE_DURATION_S
    circle_window_s: float = CIRCLE_WINDOW_S
    knobs: tuple = KNOBS
    reach_starts: int = REACH_STARTS
    reach_duration_s: float = REACH_DURATION_S
    reach_window_s: float = REACH_WINDOW_S


QUICK = Plan(methods=("paper", "pbvs"), seeds=(1,), knob_methods=("paper", "pbvs"),
             reach_methods=("paper", "pbvs"),
             circle_duration_s=1.0,
             circle_window_s=0.5, knobs=(dataclasses.replace(KNOBS[0], values=(0.3, 1.0),
                                                             shown=("0.3", "1")),),
             reach_starts=1, reach_duration_s=1.0, reach_window_s=0.5)


#: ``--full``: the issue's whole grid (every method and seed on every condition, both
#: orientations in the reach): about 530 cases, some 2.5 hours on this 2-core machine.
FULL = Plan(knob_methods=METHODS, knob_seeds=SEEDS, reach_orientations=ORIENTATIONS,
            reach_methods=METHODS)


#: The conditions every method runs with every seed.
FULL_CONDITIONS = ("headline", "nominal")


def conditions(plan: Plan) -> list[tuple[str, dict]]:
    """(name, overrides) of every circle condition: the headline, the nominal, then each
    knob's other values alone (in ``plan.knobs`` order)."""
    out = [("headline", dict(HEADLINE)), ("nominal", dict(NOMINAL))]
    for knob in plan.knobs:
        for value, shown in zip(knob.values[1:], knob.shown[1:], strict=True):
            out.append((condition_name(knob, shown), {**NOMINAL, knob.key: value}))
    return out


def condition_name(knob: Knob, shown: str) -> str:
    """A condition's folder name: the knob's last key part and its shown value."""
    tail = knob.key.rsplit(".", 1)[-1]
    value = "".join(ch if ch.isalnum() else "_" for ch in shown).strip("_")
    return f"{tail}__{value}"


def method_axes(methods, orientations) -> dict:
    return {"controller.method": list(methods), "controller.orientation": list(orientations)}


def _rig_poses_yaml(poses) -> str:
    return "[" + ", ".join(
        f"{{time_s: {p.time_s}, position: {list(p.position)}, look_at: {list(p.look_at)}, "
        f"roll_deg: {p.roll_deg}}}" for p in poses) + "]"


def circle_spec(name: str, overrides: dict, plan: Plan):
    """One condition's sweep: every method x orientation x seed; tx90_circle's first two rig
    poses, the move at ``RIG_MOVE_S``."""
    import dataclasses as dc

    from stereo_vs.scenario import load_scenario
    from stereo_vs.sweep.spec import SweepSpec

    first, second = load_scenario(BASE).cameras.rig_poses[:2]
    rig = _rig_poses_yaml([first, dc.replace(second, time_s=RIG_MOVE_S)])
    return SweepSpec(
        description=f"compare_methods: {BASE}, {name}", base=BASE,
        duration_s=plan.circle_duration_s, timeout_s=TIMEOUT_S,
        seeds=list(plan.seeds if name in FULL_CONDITIONS else plan.knob_seeds),
        overrides={**overrides, "cameras.rig_poses": rig,
                   "evaluation.perturbation_times_s": f"[{RIG_MOVE_S}]",
                   "evaluation.window_s": plan.circle_window_s},
        axes=method_axes(plan.methods if name in FULL_CONDITIONS else plan.knob_methods,
                         plan.orientations))


def reach_starts(n: int, seed: int = REACH_SEED) -> list[list[float]]:
    """``n`` start postures [deg] (6 joints, the wrist at tx90_circle's hold), drawn from
    ``default_rng(seed)``: J1-J3 uniform in :data:`REACH_BOX_DEG` (about tx90_circle's start,
    J3 at least 15 deg inside its limit, away from the elbow singularity), kept when the
    marker is 0.15-0.45 m from the static target, at least 0.15 m above the table, and at
    least 100 px inside both (true) images."""
    from stereo_vs.rig import base_pose, intrinsics_from_config, rig_extrinsics
    from stereo_vs.robot import tx90
    from stereo_vs.scenario import load_scenario
    from stereo_vs.trajectories import look_at_rotation

    scenario = load_scenario(BASE)
    plant = tx90.make_tx90_plant(X_WB=base_pose(scenario))
    context = plant.CreateDefaultContext()
    frame = plant.GetFrameByName(tx90.MARKER_FRAME)
    target = np.asarray(scenario.target.circle.center, float)
    pose = scenario.cameras.rig_poses[0]
    R_WCl = look_at_rotation(pose.position, pose.look_at, pose.roll_deg)
    R_CrCl, p_CrCl = rig_extrinsics(scenario.cameras.baseline_m, scenario.cameras.vergence_deg)
    cams = [(intrinsics_from_config(scenario.cameras.left), np.eye(3), np.zeros(3)),
            (intrinsics_from_config(scenario.cameras.right), R_CrCl, p_CrCl)]
    q0 = np.asarray(scenario.robot.q_initial_deg, float)
    rng = np.random.default_rng(seed)
    starts = []
    while len(starts) < n:
        q = q0.copy()
        q[:3] = rng.uniform(*REACH_BOX_DEG)
        plant.SetPositions(context, np.radians(q))
        p_W = plant.CalcPointsPositions(context, frame, tx90.p_MarkerFrame_Marker.reshape(3, 1),
                                        plant.world_frame()).ravel()
        distance = np.linalg.norm(p_W - target)
        if not 0.15 <= distance <= 0.45 or p_W[2] < scenario.table.top_z + 0.15:
            continue
        p_Cl = R_WCl.T @ (p_W - np.asarray(pose.position, float))
        inside = True
        for intrinsics, R_CCl, p_CCl in cams:
            p_C = R_CCl @ p_Cl + p_CCl
            u = intrinsics.fx * p_C[0] / p_C[2] + intrinsics.cx
            v = intrinsics.fy * p_C[1] / p_C[2] + intrinsics.cy
            inside &= bool(p_C[2] > 0 and 100 <= u <= intrinsics.width - 100
                           and 100 <= v <= intrinsics.height - 100)
        if inside:
            starts.append([round(float(x), 2) for x in q])
    return starts


def reach_spec(plan: Plan):
    """The static-target reach: the circle's centre held still, the first rig pose only."""
    from stereo_vs.scenario import load_scenario
    from stereo_vs.sweep.spec import SweepSpec

    scenario = load_scenario(BASE)
    rig = _rig_poses_yaml(scenario.cameras.rig_poses[:1])
    starts = [json.dumps(q) for q in reach_starts(plan.reach_starts)]
    return SweepSpec(
        description=f"compare_methods: static-target reach from {len(starts)} start postures",
        base=BASE, duration_s=plan.reach_duration_s, seeds=[1], timeout_s=TIMEOUT_S,
        overrides={**NOMINAL, "target.kind": "static",
                   "target.static_position": json.dumps(list(scenario.target.circle.center)),
                   "cameras.rig_poses": rig, "evaluation.perturbation_times_s": "[]",
                   "evaluation.window_s": plan.reach_window_s},
        axes={**method_axes(plan.reach_methods, plan.reach_orientations),
              "robot.q_initial_deg": starts})


def jobs(plan: Plan, out: Path) -> list[tuple[str, object, Path]]:
    """(name, spec, folder) of every sweep, in the order they are submitted."""
    circle = [(name, circle_spec(name, o, plan), out / name) for name, o in conditions(plan)]
    return circle[:2] + [("reach", reach_spec(plan), out / "reach")] + circle[2:]


def run(plan: Plan, out: Path, workers: int) -> dict:
    from stereo_vs.sweep.engine import run_sweeps

    todo = jobs(plan, out)
    start = time.perf_counter()
    summaries = run_sweeps([(spec, folder) for _, spec, folder in todo], workers=workers,
                           progress=sys.stderr.isatty())
    return {"wall_s": time.perf_counter() - start, "workers": workers,
            "sweeps": {name: dataclasses.asdict(s)
                       for (name, _, _), s in zip(todo, summaries, strict=True)}}


# ---------------------------------------------------------------------------- the summary


def _rows(folder: Path) -> list[dict]:
    from stereo_vs.sweep.report import load_results

    return load_results(folder)[0]


def stats(rows: list[dict]) -> dict:
    """Cases, successes, median and p95 steady error [mm] (over the cases that have one),
    errors (cases that raised)."""
    errors = np.array([r[STEADY] for r in rows if r.get(STEADY) is not None], float)
    return {"cases": len(rows), "successes": int(sum(bool(r["success"]) for r in rows)),
            "median_mm": float(np.median(errors)) if errors.size else None,
            "p95_mm": float(np.percentile(errors, 95)) if errors.size else None,
            "saturation_median": _median(rows, "saturation_fraction"),
            "estimation_median_mm": _median(rows, "estimation_error_rms_mm"),
            "orientation_error_median_deg": _median(rows, "orientation_estimate_error_deg"),
            "failed_to_run": int(sum(r["error"] is not None for r in rows))}


def _median(rows, key):
    values = [r[key] for r in rows if r.get(key) is not None]
    return float(np.median(values)) if values else None


def _by_method(rows: list[dict], plan: Plan) -> dict:
    """Per method/orientation that ran."""
    present = {(r["controller.method"], r["controller.orientation"]) for r in rows}
    return {f"{m}/{o}": stats([r for r in rows if r["controller.method"] == m
                                and r["controller.orientation"] == o])
            for m in plan.methods for o in plan.orientations if (m, o) in present}


def reach_stats(rows: list[dict]) -> dict:
    """Per start: the final and last-window errors; a run stops short (module docstring)."""
    ran = [r for r in rows if r["error"] is None and not r.get("nan_detected")]
    short = [r for r in ran if r.get("final_task_error_mm") is None
             or r["final_task_error_mm"] > SHORT_MM]
    unsettled = [r for r in ran if r[STEADY] is None or r[STEADY] > SHORT_MM]
    finals = np.array([r["final_task_error_mm"] for r in ran
                       if r.get("final_task_error_mm") is not None], float)
    return {"runs": len(rows), "reached": len(ran) - len(short), "short": len(short),
            "unsettled": len(unsettled),
            "failed": len(rows) - len(ran),
            "median_final_mm": float(np.median(finals)) if finals.size else None,
            "max_final_mm": float(finals.max()) if finals.size else None,
            "settling_median_s": _median(ran, "settling_time_s"),
            "short_starts": [r["robot.q_initial_deg"] for r in short],
            "points": [(r.get("max_task_error_mm"), r.get("final_task_error_mm"))
                       for r in ran]}


def gains(plan: Plan) -> dict:
    """The one gain set of each method, as the runs resolve it (the shipped values)."""
    from stereo_vs.scenario import load_scenario

    out = {}
    for m in plan.methods:
        c = load_scenario(BASE, [f"controller.method={m}"]).controller
        if m == "paper":
            g = c.gains
            out[m] = {"Kp": g.Kp, "K1": g.K1, "K2": g.K2, "kappa": g.kappa, "mu": g.mu,
                      "Kd": g.Kd, "Gamma": g.Gamma,
                      "reference_speed_error_limit_rad_s": g.reference_speed_error_limit_rad_s}
        else:
            k = c.classical
            out[m] = {"lambda": getattr(k, f"lambda_{m}"), "Kp": k.Kp, "Kv": k.Kv}
            if m == "broyden":
                out[m].update(alpha=k.broyden_alpha, min_step_rad=k.broyden_min_step_rad)
    return out


def summarise(plan: Plan, out: Path) -> dict:
    circle = {}
    for name, _ in conditions(plan):
        folder = out / name
        if (folder / "results.parquet").exists():
            circle[name] = _by_method(_rows(folder), plan)
    reach = {}
    if (out / "reach" / "results.parquet").exists():
        rows = _rows(out / "reach")
        reach = {f"{m}/{o}": reach_stats([r for r in rows if r["controller.method"] == m
                                          and r["controller.orientation"] == o])
                 for m in plan.reach_methods for o in plan.reach_orientations}
    return {"plan": dataclasses.asdict(plan), "nominal": NOMINAL, "headline": HEADLINE,
            "short_mm": SHORT_MM, "gains": gains(plan), "circle": circle, "reach": reach,
            "reach_starts_deg": reach_starts(plan.reach_starts)}


def write_results(summary: dict, plan: Plan, out: Path, results: Path) -> None:
    """The summary as JSON and every sweep's rows (without the scenario text) as parquet."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    results.mkdir(parents=True, exist_ok=True)
    (results / "compare_methods.json").write_text(json.dumps(summary, indent=1) + "\n")
    rows = []
    for name, _, folder in jobs(plan, out):
        if (folder / "results.parquet").exists():
            for r in _rows(folder):
                r = {k: v for k, v in r.items() if k not in ("scenario_yaml", "traceback")}
                rows.append({"sweep": name, **{k: (json.dumps(v) if isinstance(v, list) else v)
                                               for k, v in r.items()}})
    if rows:
        columns = sorted({k for r in rows for k in r})
        table = pa.table({c: pa.array([r.get(c) for r in rows]) for c in columns})
        pq.write_table(table, results / "compare_methods.parquet")


# ---------------------------------------------------------------------------- the docs


def _cell(s: dict | None) -> str:
    if not s or not s["cases"]:
        return "-"
    med = "-" if s["median_mm"] is None else f"{s['median_mm']:.1f}"
    p95 = "-" if s["p95_mm"] is None else f"{s['p95_mm']:.1f}"
    return f"{s['successes']}/{s['cases']} · {med} · {p95}"


def _rows_of(plan):
    return [(m, o) for m in plan.methods for o in plan.orientations]


def knob_table(summary: dict, plan: Plan, knob: Knob) -> list[str]:
    names = ["nominal"] + [condition_name(knob, shown) for shown in knob.shown[1:]]
    lines = ["| method | R_ClB | " + " | ".join(f"{knob.label} {v}" for v in knob.shown) + " |",
             "|---|---|" + "---|" * len(names)]
    for m, o in _rows_of(plan):
        if m not in plan.knob_methods:
            continue
        cells = [_cell(summary["circle"].get(n, {}).get(f"{m}/{o}")) for n in names]
        lines.append(f"| {m} | {o} | " + " | ".join(cells) + " |")
    return lines


def headline_table(summary: dict, plan: Plan) -> list[str]:
    lines = ["| method | R_ClB | success | median [mm] | p95 [mm] | saturated (median) | "
             "estimation (median) [mm] | R_ClB hat error at the end (median) [deg] |",
             "|---|---|---|---|---|---|---|---|"]
    for m, o in _rows_of(plan):
        s = summary["circle"].get("headline", {}).get(f"{m}/{o}")
        if not s:
            continue
        f = (lambda v, fmt: "-" if v is None else fmt.format(v))  # noqa: E731
        lines.append(f"| {m} | {o} | {s['successes']}/{s['cases']} | "
                     f"{f(s['median_mm'], '{:.1f}')} | {f(s['p95_mm'], '{:.1f}')} | "
                     f"{f(s['saturation_median'], '{:.0%}')} | "
                     f"{f(s['estimation_median_mm'], '{:.1f}')} | "
                     f"{f(s['orientation_error_median_deg'], '{:.1f}')} |")
    return lines


def reach_table(summary: dict, plan: Plan) -> list[str]:
    lines = ["| method | R_ClB | reached | stopped short | unsettled | failed | final error "
             "median / max [mm] | settling median [s] |", "|---|---|---|---|---|---|---|---|"]
    for m, o in [(m, o) for m in plan.reach_methods for o in plan.reach_orientations]:
        s = summary["reach"].get(f"{m}/{o}")
        if not s:
            continue
        fin = ("-" if s["median_final_mm"] is None
               else f"{s['median_final_mm']:.1f} / {s['max_final_mm']:.1f}")
        settle = "-" if s["settling_median_s"] is None else f"{s['settling_median_s']:.2f}"
        lines.append(f"| {m} | {o} | {s['reached']}/{s['runs']} | {s['short']} | "
                     f"{s['unsettled']} | {s['failed']} | {fin} | {settle} |")
    return lines


def plot_knobs(summary: dict, plan: Plan, docs: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    for knob in plan.knobs:
        conds = ["nominal"] + [condition_name(knob, shown) for shown in knob.shown[1:]]
        fig, axes = plt.subplots(1, len(plan.orientations), figsize=(10, 3.6), sharey=True)
        for ax, o in zip(np.atleast_1d(axes), plan.orientations, strict=True):
            for m in plan.knob_methods:
                med = [summary["circle"].get(c, {}).get(f"{m}/{o}", {}).get("median_mm")
                       for c in conds]
                ax.plot(range(len(conds)), [math.nan if v is None else v for v in med],
                        marker="o", label=m)
            ax.set_xticks(range(len(conds)), knob.shown)
            ax.set_xlabel(knob.label)
            ax.set_title(f"R_ClB {o}")
            ax.set_yscale("log")
            ax.axhline(SHORT_MM, color="grey", lw=0.8, ls="--")
            ax.grid(True, which="both", alpha=0.3)
        np.atleast_1d(axes)[0].set_ylabel("median steady error [mm]")
        np.atleast_1d(axes)[-1].legend(fontsize=7)
        fig.tight_layout()
        name = f"benchmarks_{knob.key.rsplit('.', 1)[-1]}.png"
        fig.savefig(docs / name, dpi=90)
        plt.close(fig)
        names.append(name)
    return names


def plot_reach(summary: dict, docs: Path) -> str | None:
    """Each reach run's final task error against its largest one (the start's distance)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not summary["reach"]:
        return None
    fig, ax = plt.subplots(figsize=(6, 4))
    for key, s in summary["reach"].items():
        points = np.array([p for p in s["points"] if None not in p], float).reshape(-1, 2)
        ax.scatter(points[:, 0], points[:, 1], s=14, label=key)
    ax.axhline(SHORT_MM, color="grey", lw=0.8, ls="--")
    ax.set_yscale("log")
    ax.set_xlabel("largest task error of the run [mm] (its start's distance)")
    ax.set_ylabel("final task error [mm]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    name = "benchmarks_reach.png"
    fig.savefig(docs / name, dpi=90)
    plt.close(fig)
    return name


#: docs/benchmarks.md's findings: written from the full run's numbers (the tables), kept
#: here so that the whole page is generated by this script.
FINDINGS_FILE = Path(__file__).with_name("compare_methods_findings.md")


def write_docs(summary: dict, plan: Plan, docs: Path, command: str, timing: dict | None,
               findings: bool = True):
    """docs/benchmarks.md and its PNGs; ``findings``: include :data:`FINDINGS_FILE` (the
    full run's reading; not for a quick or test run)."""
    docs.mkdir(parents=True, exist_ok=True)
    pngs = plot_knobs(summary, plan, docs)
    reach_png = plot_reach(summary, docs)
    g = summary["gains"]
    lines = [
        "# Benchmarks: the paper's method against the classical ones",
        "",
        "<!-- GENERATED by benchmarks/compare_methods.py: do not edit by hand. -->",
        "",
        f"Generated by `{command}` (the sweeps through `stereo_vs.sweep`, one Dask "
        "LocalCluster); every number below is in `benchmarks/results/compare_methods.json`, "
        "every run's row in `benchmarks/results/compare_methods.parquet`.",
        "",
        "## Setup",
        "",
        f"- Methods (`controller.method`): {', '.join(plan.methods)}; each with "
        "`controller.orientation` prior (the prior R_ClB kept) and online (Kabsch, eq. 15); "
        "the same cameras, EKFs, supervisor and constraints for all, the classical laws "
        "through one computed-torque inner loop (docs/tuning.md, \"Classical methods\").",
        f"- Circle: `{BASE}` with its first rig move advanced from 4 s to {RIG_MOVE_S:g} s (the "
        f"runs are shorter), {plan.circle_duration_s:g} s, seeds "
        f"{', '.join(map(str, plan.seeds))}; steady error = RMS task error over the last "
        f"{plan.circle_window_s:g} s (from {plan.circle_duration_s - plan.circle_window_s:g} s, "
        "after the rig move, where a kept prior is off by another angle than the one set: the "
        "headline table gives it). "
        "Success = converged (steady RMS < 10 mm), no non-finite value, no contact.",
        f"- Seeds: {', '.join(map(str, plan.seeds))} on the headline and the nominal case "
        f"(every method); seed {', '.join(map(str, plan.knob_seeds))} on the one-knob "
        f"conditions, for {', '.join(plan.knob_methods)} (the compute budget: "
        "benchmarks/compare_methods.py's docstring; stacked_ibvs and paper_kinematic servo "
        "functions of the same EKF points as pbvs, and their loops coincide with pbvs's: the "
        "headline and nominal rows). The knob tables' first column is the nominal case (all "
        "its seeds).",
        "- One knob at a time around the nominal case (pixel noise 0.3 px, focal error 0, "
        "principal point offset (0, 0) px on both cameras, prior R_ClB 10 deg off about "
        "(1, 1, 0), latency 0); the headline condition sets 1 px, 15 %, (20, 20) px and "
        "45 deg together.",
        "- One gain set per method, chosen once on the nominal case (docs/tuning.md) and "
        "used unchanged everywhere:",
        "",
    ]
    for m, values in g.items():
        lines.append(f"  - `{m}`: " + ", ".join(f"{k} {v}" for k, v in values.items()))
    lines += [
        "",
        "Cells: successes/cases · median · p95 steady error [mm] (over the seeds).",
        "",
        "## Headline: 1 px noise, 15 % focal error, (20, 20) px principal point, 45 deg prior",
        "",
        *headline_table(summary, plan),
        "",
    ]
    if findings and FINDINGS_FILE.exists():
        lines += ["## Findings", "", FINDINGS_FILE.read_text().strip(), ""]
    for knob, png in zip(plan.knobs, pngs, strict=True):
        lines += [f"## {knob.label[0].upper()}{knob.label[1:]}", "", *knob_table(summary, plan,
                                                                                   knob),
                  "", f"![median steady error against {knob.label}]({png})", ""]
    lines += [
        "## Static-target reach (Remark 3: no local minima)",
        "",
        f"{', '.join(plan.reach_methods)} (the methods with an image Jacobian; pbvs's is "
        f"the identity) from {plan.reach_starts} start postures drawn once (seeded; R_ClB "
        f"{'/'.join(plan.reach_orientations)}, 10 deg off: the online start-up "
        "identification would first move the arm about its start; "
        f"`compare_methods.reach_starts`: J1-J3 uniform in {REACH_BOX_DEG[0]} .. "
        f"{REACH_BOX_DEG[1]} deg, the marker 0.15-0.45 m from the target and in view), "
        "the target still at the "
        f"circle's centre, the rig fixed, {plan.reach_duration_s:g} s, nominal knowledge. A run "
        f"**stops short** when its final task error is above {SHORT_MM:g} mm although it ran to "
        "the end without a non-finite value; it is **unsettled** when its RMS task error over "
        f"the last {plan.reach_window_s:g} s is above {SHORT_MM:g} mm (it may still have been "
        "approaching); \"failed\" = raised or went non-finite.",
        "",
        *reach_table(summary, plan),
        "",
    ]
    if reach_png:
        lines += [f"![final against largest task error of each reach run]({reach_png})", ""]
    if timing:
        lines += ["## Cost", "",
                  f"{timing['workers']} workers, {timing['wall_s'] / 60:.1f} min wall for the "
                  "cases run in the last invocation (machine shared; not a performance "
                  "figure).", ""]
    (docs / "benchmarks.md").write_text("\n".join(lines))


def generate(plan: Plan, out: Path, results: Path, docs: Path, workers: int = 2,
             run_cases: bool = True, command: str = "python3 benchmarks/compare_methods.py"
             ) -> dict:
    """Runs the missing cases (``run_cases``), then writes the results and the docs; returns
    the summary."""
    timing = run(plan, out, workers) if run_cases else None
    summary = summarise(plan, out)
    if timing is None and (results / "compare_methods.json").exists():
        timing = json.loads((results / "compare_methods.json").read_text()).get("timing")
    summary["timing"] = timing
    write_results(summary, plan, out, results)
    write_docs(summary, plan, docs, command, timing, findings=plan == Plan())
    return summary


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, help="sweep folders (default out/compare_methods)")
    parser.add_argument("--results", type=Path, help="default benchmarks/results")
    parser.add_argument("--docs", type=Path, help="default docs")
    grid = parser.add_mutually_exclusive_group()
    grid.add_argument("--quick", action="store_true", help="a smoke test (tiny grid)")
    grid.add_argument("--full", action="store_true",
                      help="every method and seed on every condition (about 530 cases)")
    parser.add_argument("--report-only", action="store_true", help="no new runs")
    args = parser.parse_args(argv)
    plan = QUICK if args.quick else FULL if args.full else Plan()
    scratch = Path(tempfile.mkdtemp(prefix="compare_methods_")) if args.quick else None
    out = args.out or (scratch / "sweeps" if scratch else ROOT / "out" / "compare_methods")
    results = args.results or (scratch / "results" if scratch else ROOT / "benchmarks/results")
    docs = args.docs or (scratch / "docs" if scratch else ROOT / "docs")
    command = "python3 benchmarks/compare_methods.py" + (
        " --quick" if args.quick else " --full" if args.full else "")
    generate(plan, out, results, docs, args.workers, not args.report_only, command)
    print(f"results: {results / 'compare_methods.json'}; docs: {docs / 'benchmarks.md'}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONPATH", str(ROOT))
    sys.exit(main())
