"""Peak resident memory of a long run, logs and Meshcat recording included.

Target (ISSUE): a 60 s run of ``tx90_circle`` stays under 1.5 GB peak RSS. The run goes through
the real CLI path (``stereo-vs simulate``) in a child process, so the number is the whole
process's ``ru_maxrss`` with nothing else in it.

    python3 benchmarks/memory.py [--duration 60] [--scenario tx90_circle]

Writes ``benchmarks/results/memory.json``.
"""

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="tx90_circle")
    parser.add_argument("--duration", type=float, default=60.0)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "stereo_vs.cli", "simulate", args.scenario, "--duration",
             str(args.duration), "--out", out, "--quiet"],
            check=True,
        )
        wall = time.perf_counter() - start
        sizes = {p.name: p.stat().st_size for p in Path(out).iterdir()}
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0  # Linux: kB
    result = {
        "scenario": args.scenario,
        "duration_s": args.duration,
        "peak_rss_mb": round(peak_mb, 1),
        "target_mb": 1536,
        "within_target": peak_mb < 1536,
        "wall_time_s": round(wall, 1),
        "output_bytes": sizes,
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "memory.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
