"""Per-tick cost of ConstraintForces (paper Section IV) on the controller's own scene.

Each 1 ms tick is timed around what the Simulator runs for this system: the evaluation of
``tau_constraint`` (the cached signed-distance query, Jacobians and barriers; TorqueOutput's
update asks for it) plus the system's own periodic update (the bad-evaluation counter,
``EvalUniquePeriodicDiscreteUpdate`` + ``SetDiscreteState``). The inputs q, v are fixed
outside the timed region. Scene: the default table plus two obstacles (a box and a sphere)
near the default workspace. Cases: a static pose far from everything; static poses near
the table (4 pairs inside), folded near itself, near the elbow singularity; and a 2 s
joint sweep from the default pose down to the table, past the obstacles (what a run sees).
Target: <= 150 us median per tick. Provisional: 2 shared cores. Usage::

    python3 benchmarks/constraint_forces.py [--ticks 2000]

writes ``benchmarks/results/constraint_forces.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform

from stereo_vs.robot import controller_scene as cs
from stereo_vs.scenario import ConstraintsConfig, ObstacleConfig, TableConfig
from stereo_vs.systems.constraint_forces import STATUS, ConstraintForces

POSES_DEG = {
    "far": [-90.0, 30.0, 90.0, 0.0, -30.0, 0.0],
    "near_table": [-90.0, 90.0, 60.0, 0.0, -30.0, 0.0],
    "folded_near_itself": [19.0, -32.0, -128.0, 0.0, -105.0, 0.0],
    "near_elbow_singularity": [-90.0, 30.0, 5.0, 0.0, -30.0, 0.0],
}
OBSTACLES = [
    ObstacleConfig(name="box", shape="box", size=[0.1, 0.1, 0.5], position=[0.3, -0.8, 0.45]),
    ObstacleConfig(name="ball", shape="sphere", size=[0.08], position=[-0.25, -0.75, 0.35]),
]


def make_system(manipulability: bool):
    constraints = ConstraintsConfig(enabled=True)
    constraints.manipulability.enabled = manipulability
    X_WB = RigidTransform()
    scene = cs.make_controller_scene(1.3, cs.obstacles_in_base(OBSTACLES, X_WB),
                                     cs.table_in_base(TableConfig(), X_WB))
    system = ConstraintForces(scene, constraints)
    return system, system.CreateDefaultContext()


def time_ticks(system, context, q_of_tick, v_of_tick, ticks: int) -> dict:
    q_port, v_port = system.GetInputPort("q"), system.GetInputPort("v")
    tau_port = system.GetOutputPort("tau_constraint")
    status_port = system.GetOutputPort("constraint_status")
    ns, active = [], []
    for n in range(ticks + 50):
        context.SetTime(n * 1e-3)
        q_port.FixValue(context, q_of_tick(n))
        v_port.FixValue(context, v_of_tick(n))
        start = time.perf_counter_ns()
        tau_port.Eval(context)
        context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context))
        elapsed = time.perf_counter_ns() - start
        if n >= 50:  # skip the warm-up
            ns.append(elapsed)
            status = status_port.Eval(context)
            active.append(sum(status[STATUS[f"{k}_active"]]
                              for k in ("obstacles", "self_collision", "table")))
    us = np.asarray(ns) / 1e3
    return {
        "ticks": int(us.size),
        "p10_us": float(np.percentile(us, 10)),  # the least disturbed ticks: intrinsic cost
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "mean_distance_pairs_inside": float(np.mean(active)),
        "bad_evaluations": int(status_port.Eval(context)[STATUS["bad_evaluations"]]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=2000, help="timed ticks per case")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    cases = {}
    for manipulability in (False, True):
        system, context = make_system(manipulability)
        suffix = "_with_manipulability" if manipulability else ""
        for name, q_deg in POSES_DEG.items():
            q = np.radians(q_deg)
            # Small seeded jitter so every tick recomputes (the cache keys on the inputs).
            cases[name + suffix] = time_ticks(
                system, context, lambda n, q=q: q + rng.normal(0.0, 1e-4, 6),
                lambda n: rng.normal(0.0, 0.05, 6), args.ticks)
        q0, q1 = np.radians(POSES_DEG["far"]), np.radians(POSES_DEG["near_table"])
        sweep = 2000  # ticks: 2 s from the default pose to the table

        def q_sweep(n, q0=q0, q1=q1, sweep=sweep):
            s = 0.5 - 0.5 * np.cos(np.pi * min(n, sweep) / sweep)
            return q0 + s * (q1 - q0)

        cases["sweep_to_table" + suffix] = time_ticks(
            system, context, q_sweep,
            lambda n: (q_sweep(n + 1) - q_sweep(n)) / 1e-3, args.ticks)
    result = {
        "what": "ConstraintForces per 1 ms tick: tau_constraint evaluation (distance query, "
        "Jacobians, barriers) + its periodic counter update",
        "target_median_us": 150.0,
        "machine": {"python": platform.python_version(), "processor": platform.processor()},
        "provisional": "2 shared cores, other jobs running",
        "cases": cases,
    }
    out = Path(__file__).parent / "results" / "constraint_forces.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    for name, case in cases.items():
        print(f"{name}: median {case['median_us']:.1f} us (p10 {case['p10_us']:.1f}, "
              f"p99 {case['p99_us']:.1f}), "
              f"{case['mean_distance_pairs_inside']:.1f} pairs inside")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
