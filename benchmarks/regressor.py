"""Per-call cost of the eq. (17) regressor: generated code vs ``symbolic.Evaluate``.

Times ``stereo_vs.robot.regressor.evaluate`` (the cached generated module) on seeded random
inputs, one call at a time, as the 1 ms controller update calls it; ``lumped_parameters``
(done once per controller build); and, for scale, the same Y_r through Drake's
``symbolic.Evaluate`` and a fresh derivation (``generate_regressor``). Target: <= 150 us
per ``evaluate`` call. Provisional: the machine has 2 cores shared with other work.
Usage::

    python3 benchmarks/regressor.py [--calls 5000]

writes ``benchmarks/results/regressor.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import pydrake.symbolic as sym

from stereo_vs.robot import regressor
from stereo_vs.robot.tx90 import make_tx90_plant

RESULT = Path(__file__).resolve().parent / "results" / "regressor.json"


def _stats_us(seconds) -> dict[str, float]:
    values = np.asarray(seconds) * 1e6
    return {"median_us": float(np.median(values)), "p99_us": float(np.percentile(values, 99)),
            "max_us": float(values.max()), "calls": int(values.size)}


def _time_each(function, arguments) -> list[float]:
    durations = []
    for args in arguments:
        start = time.perf_counter()
        function(*args)
        durations.append(time.perf_counter() - start)
    return durations


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=5000)
    parser.add_argument("--symbolic-calls", type=int, default=200)
    args = parser.parse_args(argv)

    rng = np.random.default_rng(0)
    inputs = [tuple(rng.uniform(-2.0, 2.0, 3) for _ in range(4)) for _ in range(args.calls)]
    regressor.evaluate(*inputs[0])  # warm-up
    generated_cost = _stats_us(_time_each(regressor.evaluate, inputs))

    plant = make_tx90_plant(weld_wrist_at=(0.0, 0.0, 0.0))
    context = plant.CreateDefaultContext()
    lumped_cost = _stats_us(_time_each(lambda: regressor.lumped_parameters(plant, context),
                                       [()] * 200))

    start = time.perf_counter()
    generated = regressor.generate_regressor(plant, '"""benchmark"""\n')
    derivation_s = time.perf_counter() - start
    Y_symbolic = generated.symbolic_Y_r()
    environments = [generated.symbolic.environment(*x) for x in inputs[: args.symbolic_calls]]
    symbolic_cost = _stats_us(
        _time_each(lambda env: sym.Evaluate(Y_symbolic, env), [(env,) for env in environments])
    )

    result = {
        "what": "eq. (17) regressor Y_r (3 x m), TX90 joints 1-3, wrist welded",
        "num_parameters_m": len(regressor.PARAMETER_NAMES),
        "evaluate_generated": generated_cost,
        "lumped_parameters": lumped_cost,
        "evaluate_symbolic_reference": symbolic_cost,
        "derivation_and_codegen_s": derivation_s,
        "target_us_per_call": 150.0,
        "machine": {"python": platform.python_version(), "processor": platform.processor(),
                    "note": "2 shared cores; provisional"},
    }
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
