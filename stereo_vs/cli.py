"""The ``stereo-vs`` command line: run a scenario, list the bundled ones, draw a Diagram.

::

    stereo-vs simulate SCENARIO [--set dotted.key=value ...] [--duration S] [--out DIR]
                                [--overwrite] [--meshcat] [--no-replay] [--quiet]
    stereo-vs scenarios
    stereo-vs diagram SCENARIO [--set ...] --svg FILE
    stereo-vs emulate SCENARIO --robot-port PORT --tracker udp://HOST:PORT [options]
    stereo-vs deploy SCENARIO --robot udp://HOST:PORT --tracker udp://HOST:PORT [options]
    stereo-vs track --left DEVICE --right DEVICE --to udp://HOST:PORT [options]
    stereo-vs sweep SPEC --out DIR [--workers N | --scheduler ADDRESS] [options]
    stereo-vs sweep-report DIR
    stereo-vs keygen FILE [--force]

``emulate`` (``hardware_interface.emulator``), ``deploy`` (``hardware_interface.deploy``) and
``track`` (``hardware_interface.stereo_tracker``) are the deployment of
``hardware_interface/PROTOCOL.md``; each documents its options and outputs. Each needs
``--key FILE`` (written by ``keygen``, ``hardware_interface.options``) or ``--insecure``.

``SCENARIO`` is a bundled name (``stereo-vs scenarios``) or a path to a YAML file; ``--set``
uses the same typed override path as :func:`stereo_vs.scenario.load_scenario` (each sets the one
field it names). A bad scenario, option or output folder prints one line and exits with code 2,
before anything is simulated or written.

``simulate`` writes into ``DIR`` (default ``out/<scenario file name without .yaml>``; the
scenario's ``name`` is a label, never a path): ``metrics.json`` (``docs/metrics.md``),
``log.npz`` (the log of ``stereo_vs.simulation``), ``figure.png`` (Fig. 3), ``replay.html``
(Meshcat's self-contained replay) and ``scenario.yaml`` (the fully resolved scenario). The
files are written into a temporary folder beside ``DIR`` (``.DIR.*.tmp``) and moved into place
when complete, so ``DIR`` holds one whole run or nothing. A non-empty ``DIR`` is refused unless
``--overwrite``, which replaces it whole (only when it holds nothing but a run's outputs).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from stereo_vs.scenario import (
    ScenarioError,
    bundled_scenarios,
    dump_scenario,
    load_scenario,
    scenario_path,
)

#: The files ``simulate`` writes (``replay.html`` only without ``--no-replay``).
OUTPUT_FILES = ("metrics.json", "log.npz", "figure.png", "replay.html", "scenario.yaml")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit code 2), like every other bad input."""

    def error(self, message):
        print(f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)",
              file=sys.stderr)
        raise SystemExit(2)


def _duration(text: str) -> float:
    """``--duration S``: a finite, positive number of seconds."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {text!r}")
    return value


def _add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="bundled scenario name or path to a scenario YAML")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE",
                        help="override one field, e.g. --set target.circle.omega=5 (repeatable)")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="stereo-vs",
        description="Uncalibrated 3D stereo image-based dynamic visual servoing on Drake.")
    commands = parser.add_subparsers(dest="command", required=True)

    simulate = commands.add_parser("simulate", help="run a scenario and write its results")
    _add_scenario_arguments(simulate)
    simulate.add_argument("--duration", type=_duration, metavar="S",
                          help="simulated time [s] (the override duration_s=S)")
    simulate.add_argument("--out", type=Path, metavar="DIR",
                          help="output folder, new or empty (default: out/<scenario file name>)")
    simulate.add_argument("--overwrite", action="store_true",
                          help="replace a previous run's output folder whole")
    simulate.add_argument("--meshcat", action="store_true",
                          help="print Meshcat's URL and run at real time so a browser can watch")
    simulate.add_argument("--no-replay", action="store_true",
                          help="do not record the run into replay.html")
    simulate.add_argument("--quiet", action="store_true", help="no progress bar")
    simulate.set_defaults(run=_simulate)

    scenarios = commands.add_parser("scenarios", help="list the bundled scenarios")
    scenarios.set_defaults(run=_scenarios)

    diagram = commands.add_parser("diagram", help="draw the top-level Diagram to SVG")
    _add_scenario_arguments(diagram)
    diagram.add_argument("--svg", type=Path, required=True, metavar="FILE",
                         help="SVG file to write (needs graphviz's dot)")
    diagram.set_defaults(run=_diagram)

    from stereo_vs.hardware_interface import (  # light: no pydrake until used
        deploy,
        emulator,
        options,
    )

    emulate = commands.add_parser("emulate", help="the robot and tracker side, emulated")
    _add_scenario_arguments(emulate)
    emulator.add_arguments(emulate)
    emulate.set_defaults(run=_emulate)

    deploy_parser = commands.add_parser("deploy", help="the controller against the bridge")
    _add_scenario_arguments(deploy_parser)
    deploy.add_arguments(deploy_parser)
    deploy_parser.set_defaults(run=_deploy)

    from stereo_vs.sweep import engine as sweep_engine  # light: Dask is imported on use
    from stereo_vs.sweep import report as sweep_report

    sweep = commands.add_parser("sweep", help="run a sweep spec's cases on Dask")
    sweep_engine.add_arguments(sweep)
    sweep.set_defaults(run=sweep_engine.run)
    sweep_report_parser = commands.add_parser("sweep-report", help="a sweep's maps and report")
    sweep_report.add_arguments(sweep_report_parser)
    sweep_report_parser.set_defaults(run=sweep_report.run)
    keygen = commands.add_parser("keygen", help="write a fresh shared key for --key")
    options.add_keygen_arguments(keygen)
    keygen.set_defaults(run=options.run_keygen)

    # Listed here for --help; main() hands its arguments to the tracker's own parser.
    commands.add_parser("track", add_help=False,
                        help="stream the stereo tracker from two cameras "
                        "(options: stereo-vs track --help)")
    return parser


def _format(value, spec: str, unit: str = "") -> str:
    return "n/a" if value is None else f"{value:{spec}}{unit}"


def summary_lines(name: str, metrics: dict, out: Path, files) -> list[str]:
    """The few lines ``simulate`` ends with: headline metrics and where the files are."""
    m = metrics
    verdict = "yes" if m["converged"] else "no"
    if m["nan_detected"]:
        verdict += " (non-finite values detected)"
    torque = _format(None if m["max_torque_fraction"] is None
                     else 100 * m["max_torque_fraction"], ".0f", "%")
    saturation = _format(None if m["saturation_fraction"] is None
                         else 100 * m["saturation_fraction"], ".1f", "%")
    lines = [
        f"{name}: {m['sim_time_s']:.2f} s simulated in {m['wall_time_s']:.1f} s "
        f"(real-time factor {_format(m['realtime_factor'], '.2f')})",
        f"  steady task error {_format(m['steady_task_error_rms_mm'], '.2f', ' mm')} RMS, "
        f"visual {_format(m['steady_visual_error_rms_px'], '.2f', ' px')} RMS, "
        f"converged: {verdict}",
        f"  max torque {torque} of the TX90 limit, saturated ticks {saturation}, "
        f"R_ClB estimate error {_format(m['orientation_estimate_error_deg'], '.2f', ' deg')}",
    ]
    if m["perturbations"]:
        peak = _format(m["peak_task_error_after_perturbation_mm"], ".1f", " mm")
        recovery = _format(m["recovery_time_s"], ".2f", " s")
        lines.append(f"  after perturbations: peak {peak}, recovery {recovery}"
                     + ("" if m["recovered"] else " (not recovered)"))
    lines.append(f"  wrote {', '.join(files)} to {out}")
    return lines


def _progress_bar(total_s: float, disable: bool):
    from tqdm import tqdm

    bar = tqdm(total=total_s, unit="s", disable=disable, file=sys.stderr,
               bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s sim [{elapsed}<{remaining}]")

    def progress(t_now: float, t_end: float) -> None:
        bar.update(t_now - bar.n)

    return bar, progress


class OutputError(ScenarioError):
    """An output folder or file that cannot be used (refused before the run, exit code 2)."""


def default_out(scenario_arg: str) -> Path:
    """``out/<scenario file name without .yaml>``: one path component, never the scenario's
    ``name`` field."""
    return Path("out") / scenario_path(scenario_arg).stem


def prepare_out(out: Path, overwrite: bool) -> Path:
    """Checks ``--out`` and creates the temporary folder beside it that the run writes into.

    Refused (``OutputError``): ``out`` is a file; ``out`` is not empty and ``overwrite`` is
    not set; ``overwrite`` is set but ``out`` holds something that is not a run's output (it
    would be lost); the parent cannot be created or written.
    """
    if out.exists() or out.is_symlink():
        if not out.is_dir() or out.is_symlink():
            raise OutputError(f"--out {out}: exists and is not a folder")
        present = sorted(p.name for p in out.iterdir())
        if present and not overwrite:
            raise OutputError(f"--out {out}: is not empty ({', '.join(present[:5])}"
                              f"{', ...' if len(present) > 5 else ''}); choose a new folder "
                              f"or pass --overwrite to replace it")
        foreign = [name for name in present
                   if name not in OUTPUT_FILES or not (out / name).is_file()]
        if foreign:
            raise OutputError(f"--out {out}: --overwrite replaces only a run's output folder, "
                              f"and this one also holds {', '.join(foreign[:5])}")
    parent = out.absolute().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=parent))
    except OSError as e:
        raise OutputError(f"--out {out}: cannot write beside it in {parent} "
                          f"({e.strerror or e})") from e


def publish_out(staging: Path, out: Path) -> None:
    """Moves the complete ``staging`` folder to ``out`` (replacing a previous run whole)."""
    old = None
    if out.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=staging.parent))
        os.replace(out, old / "run")
    os.replace(staging, out)
    if old is not None:
        shutil.rmtree(old)


def write_outputs(folder: Path, scenario, result, metrics: dict, replay: bool) -> list[str]:
    """The run's files in ``folder`` (only there); returns their names as written."""
    from stereo_vs.plotting import plot_figure3

    (folder / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    np.savez_compressed(folder / "log.npz", **result.log)
    (folder / "scenario.yaml").write_text(dump_scenario(scenario))
    plot_figure3(result.log, folder / "figure.png", title=scenario.name)
    written = ["metrics.json", "log.npz", "figure.png", "scenario.yaml"]
    if replay and result.replay_html is not None:
        (folder / "replay.html").write_text(result.replay_html)
        written.insert(3, "replay.html")
    return written


def _simulate(args) -> int:
    overrides = list(args.overrides)
    if args.duration is not None:
        overrides.append(f"duration_s={args.duration!r}")
    scenario = load_scenario(args.scenario, overrides)
    out = args.out if args.out is not None else default_out(args.scenario)
    staging = prepare_out(out, args.overwrite)
    try:
        # Imported here: building needs the whole controller, listing scenarios does not.
        from stereo_vs.metrics import compute_metrics
        from stereo_vs.simulation import run_scenario

        meshcat = None
        if args.meshcat or not args.no_replay:
            from pydrake.geometry import Meshcat

            meshcat = Meshcat()
            if args.meshcat:
                print(f"Meshcat: {meshcat.web_url()}", flush=True)
        bar, progress = _progress_bar(scenario.duration_s,
                                      disable=args.quiet or not sys.stderr.isatty())
        try:
            result = run_scenario(scenario, meshcat=meshcat, progress=progress,
                                  realtime_rate=1.0 if args.meshcat else 0.0)
        finally:
            bar.close()
        metrics = compute_metrics(result.log, scenario, result.wall_time_s, result.sim_time_s)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)  # no result: leave nothing behind
        raise
    try:
        written = write_outputs(staging, scenario, result, metrics, not args.no_replay)
        publish_out(staging, out)
    except OSError as e:
        print(f"stereo-vs: writing the results failed ({e}); what was written is in "
              f"{staging}", file=sys.stderr)
        return 1
    print("\n".join(summary_lines(scenario.name, metrics, out, written)))
    return 0


def _scenarios(args) -> int:
    for name, first_line in bundled_scenarios():
        print(f"{name:<24} {first_line}")
    return 0


def _check_svg(svg: Path) -> None:
    """``--svg FILE``: a file (new or replaced) in a folder that exists or can be made."""
    if svg.is_dir():
        raise OutputError(f"--svg {svg}: is a folder; give a file name")
    if svg.suffix.lower() != ".svg":
        raise OutputError(f"--svg {svg}: must end in .svg")
    try:
        svg.absolute().parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"--svg {svg}: cannot create its folder ({e.strerror or e})") from e
    if not os.access(svg.absolute().parent, os.W_OK):
        raise OutputError(f"--svg {svg}: its folder is not writable")


def _write_atomic(path: Path, text: str | bytes) -> None:
    """Writes ``path`` through a temporary file beside it (never a half-written file)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.absolute().parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(text.encode() if isinstance(text, str) else text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _diagram(args) -> int:
    scenario = load_scenario(args.scenario, args.overrides)
    svg = args.svg
    _check_svg(svg)
    from stereo_vs.simulation import build_simulation

    dot_text = build_simulation(scenario).diagram.GetGraphvizString(max_depth=2)
    dot = shutil.which("dot")
    if dot is None:
        dot_file = svg.with_suffix(".dot")
        _write_atomic(dot_file, dot_text)
        print(f"stereo-vs: graphviz 'dot' not found; wrote {dot_file} instead of {svg}",
              file=sys.stderr)
        return 1
    done = subprocess.run([dot, "-Tsvg"], input=dot_text.encode(), capture_output=True,
                          check=False)
    if done.returncode != 0:
        print(f"stereo-vs: dot failed: {done.stderr.decode(errors='replace').strip()}",
              file=sys.stderr)
        return 1
    _write_atomic(svg, done.stdout)
    print(f"wrote {svg}")
    return 0


def _emulate(args) -> int:
    from stereo_vs.hardware_interface import emulator

    return emulator.run(args, load_scenario(args.scenario, args.overrides))


def _deploy(args) -> int:
    from stereo_vs.hardware_interface import deploy

    overrides = list(args.overrides)
    # Every system runs at the bridge cycle unless the controller period is set explicitly.
    if not any(o.split("=", 1)[0].strip() == "controller.period_s" for o in overrides):
        overrides.append(f"controller.period_s={1e-3 * args.cycle_ms!r}")
    return deploy.run(args, load_scenario(args.scenario, overrides))


def _track(argv) -> int:
    """``stereo-vs track ARGS``: ``hardware_interface.stereo_tracker.main(ARGS)``."""
    try:
        from stereo_vs.hardware_interface import stereo_tracker
    except ImportError as error:
        print(f"stereo-vs: track is not available ({error})", file=sys.stderr)
        return 1
    try:
        return int(stereo_tracker.main(list(argv)) or 0)
    except SystemExit as e:  # its argparse's usage errors and --help
        return int(e.code or 0)


def main(argv=None) -> int:
    """Entry point of the ``stereo-vs`` console script; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["track"]:
        return _track(argv[1:])
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse's usage errors (2) and --help (0)
        return int(e.code or 0)
    try:
        return args.run(args)
    except OutputError as e:
        print(f"stereo-vs: output error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    except ScenarioError as e:
        print(f"stereo-vs: scenario error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("stereo-vs: interrupted; no results written", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. ``stereo-vs scenarios | head -1``: the reader left
        # Python would report the pipe again when it flushes stdout at exit.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
