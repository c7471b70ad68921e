"""The sweep engine on a real 2-worker LocalCluster: cases, a failing case, resume, report.

The failing cases fail on purpose inside the real worker processes: the scenario layer
refuses every invalid scenario before a sweep starts (a valid one runs without an exception,
``tests/test_validation_scenarios.py``), so the ``client`` fixture makes the workers'
``run_scenario`` raise for ``controller.gains.kappa = 30``, as a case that diverges or hits a
bug would, and the sweep must record it and complete the others.
"""

import json
import re
import shutil
import textwrap

import pyarrow.parquet as pq
import pytest

from stereo_vs.cli import main
from stereo_vs.sweep.engine import ROW_COLUMNS, contact, flatten, run_case, run_sweep
from stereo_vs.sweep.report import write_report
from stereo_vs.sweep.spec import (
    SWEEP_DIR,
    SweepError,
    check_values,
    column_values,
    draw_samples,
    expand_cases,
    load_sweep_spec,
)

SMALL_SPEC = """\
description: 2 axes x 2 values x 2 seeds; the workers fail every kappa 30 case on purpose
base: tx90_circle
duration_s: 0.2
seeds: [1, 2]
timeout_s: 300
overrides:
  controller.supervisor.target_settle_s: 0.0
axes:
  controller.gains.kappa: [20.0, 30.0]
  cameras.pixel_noise_std_px: [0.3, 1.0]
"""
LAM, NOISE = "controller.gains.kappa", "cameras.pixel_noise_std_px"
FAILING = 30.0  # the kappa value whose cases the workers fail on purpose
INJECTED = "RuntimeError: injected failure"


def _write(tmp_path, text, name="spec.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0", silence_logs=40) as cluster:
        yield cluster


@pytest.fixture(scope="module")
def client(cluster):
    from distributed import Client

    def fail_on_purpose():  # runs in each worker process (pickled by value: it is nested)
        import stereo_vs.simulation as simulation

        real = simulation.run_scenario

        def run_scenario(scenario, *args, **kwargs):
            if scenario.controller.gains.kappa == 30.0:
                raise RuntimeError("injected failure (a case that breaks inside its worker)")
            return real(scenario, *args, **kwargs)

        simulation.run_scenario = run_scenario

    with Client(cluster) as client:
        client.run(fail_on_purpose)
        yield client


@pytest.fixture(scope="module")
def swept(client, tmp_path_factory):
    """The small spec run once into a folder: (spec, out, summary, rows)."""
    tmp = tmp_path_factory.mktemp("sweep")
    spec = load_sweep_spec(_write(tmp, SMALL_SPEC))
    out = tmp / "out"
    summary = run_sweep(spec, out, client=client, progress=False)
    rows = pq.read_table(out / "results.parquet").to_pylist()
    return spec, out, summary, rows


@pytest.mark.slow
def test_every_case_has_a_row_and_only_the_failing_cases_fail(swept):
    spec, out, summary, rows = swept
    assert (summary.cases, summary.skipped, summary.executed) == (8, 0, 8)
    assert summary.failed == 4 and len(rows) == 8
    assert len({r["case_hash"] for r in rows}) == 8
    assert sorted(r["seed"] for r in rows) == [1, 1, 1, 1, 2, 2, 2, 2]
    for row in rows:
        assert set(ROW_COLUMNS) <= set(row)
        assert row["case_wall_time_s"] > 0 and row["case_cpu_time_s"] > 0
        assert row["worker"].startswith("tcp://")
        assert row["controller.supervisor.target_settle_s"] == 0.0  # the fixed override's column
        if row[LAM] == FAILING:
            assert row["error"].startswith(INJECTED)
            assert "Traceback" in row["traceback"]
            assert row["success"] is False and row["steady_task_error_rms_mm"] is None
        else:
            assert row["error"] is None and row["traceback"] is None
            assert row["sim_time_s"] == pytest.approx(0.2)
            assert row["steady_task_error_rms_mm"] > 0
            assert row["success"] == (row["converged"] and not row["nan_detected"])
            assert len([k for k in row if k.startswith("saturation_fraction_per_joint.")]) == 6
    # Both workers took cases: the sweep is spread over the cluster.
    assert len({r["worker"] for r in rows}) == 2


@pytest.mark.slow
def test_a_rerun_runs_nothing_and_keeps_the_rows(swept, client):
    spec, out, _, rows = swept
    again = run_sweep(spec, out, client=client, progress=False)
    assert (again.executed, again.skipped, again.failed) == (0, 8, 0)
    assert pq.read_table(out / "results.parquet").to_pylist() == rows


@pytest.mark.slow
def test_an_interrupted_sweep_resumes_only_its_missing_cases(swept, client, tmp_path):
    spec, out, _, rows = swept
    # A copy of the folder whose journal's last row was torn mid-line, without the parquet
    # file: as if the sweep had been killed while writing it.
    lines = (out / "journal.jsonl").read_text().splitlines()
    partial = tmp_path / "partial"
    partial.mkdir()
    (partial / "journal.jsonl").write_text("\n".join(lines[:7]) + "\n" + lines[7][:40])
    resumed = run_sweep(spec, partial, client=client, progress=False)
    assert (resumed.executed, resumed.skipped) == (1, 7)
    again = pq.read_table(partial / "results.parquet").to_pylist()
    assert [r["case_hash"] for r in again] == [r["case_hash"] for r in rows]
    assert [r["error"] for r in again] == [r["error"] for r in rows]


@pytest.mark.slow
def test_retry_failed_runs_the_failed_cases_only(swept, client, tmp_path):
    spec, out, _, rows = swept
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    again = run_sweep(spec, copy, client=client, progress=False, retry_failed=True)
    assert (again.executed, again.skipped, again.failed) == (4, 4, 4)
    retried = pq.read_table(copy / "results.parquet").to_pylist()
    assert [r["error"] for r in retried] == [r["error"] for r in rows]
    assert len((copy / "journal.jsonl").read_text().splitlines()) == 12


@pytest.mark.slow
def test_the_report_tables_match_the_parquet_rows(swept):
    spec, out, _, rows = swept
    path = write_report(out)
    assert path == out / "report.md"
    for name in ("report.json", f"curve__{LAM}.png", f"curve__{NOISE}.png",
                 f"map__{LAM}__{NOISE}.png"):
        assert (out / name).stat().st_size > 0, name
    report = json.loads((out / "report.json").read_text())
    (pair,) = report["pairs"]
    assert pair["axes"] == [LAM, NOISE]
    text = path.read_text()
    for cell in pair["cells"]:
        # Independently of the report: success = no error, converged, finite, no contact.
        mine = [r for r in rows if r[LAM] == cell[LAM] and r[NOISE] == cell[NOISE]]
        ok = [r for r in mine if r["error"] is None and r["converged"]
              and not r["nan_detected"] and not contact(r)]
        assert (cell["cases"], cell["successes"]) == (len(mine), len(ok)) == (2, len(ok))
        line = f"| {cell[LAM]:g} | {cell[NOISE]:g} | 2 | {len(ok)}/2 "
        assert line in text
    assert sum(c["successes"] for c in pair["cells"]) == sum(r["success"] for r in rows)
    assert all(c["successes"] == 0 for c in pair["cells"] if c[LAM] == FAILING)
    assert re.search(r"\| 4 \| RuntimeError: injected failure", text)


@pytest.mark.slow
def test_the_cli_runs_on_an_existing_scheduler_and_reports(cluster, tmp_path, capsys):
    spec = _write(tmp_path, "base: tx90_circle\nduration_s: 0.2\nseeds: [3]\n")
    argv = ["sweep", str(spec), "--out", str(tmp_path / "out"), "--quiet",
            "--scheduler", cluster.scheduler_address]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "1 cases, 0 already done, 1 run (0 failed)" in out
    assert "- 1 cases: 1 succeeded" in (tmp_path / "out" / "report.md").read_text()
    (row,) = pq.read_table(tmp_path / "out" / "results.parquet").to_pylist()
    assert row["error"] is None and row["seed"] == 3 and row["success"]
    assert main(argv + ["--no-report"]) == 0
    assert "1 cases, 1 already done, 0 run" in capsys.readouterr().out


@pytest.mark.slow
def test_a_monte_carlo_sweep_records_its_draws_and_reports_them(client, tmp_path):
    spec = load_sweep_spec(_write(tmp_path, """\
        base: tx90_circle
        duration_s: 0.2
        seeds: [4]
        samples: 3
        distributions:
          controller.knowledge.focal_error_fraction: {uniform: [-0.3, 0.3]}
          cameras.latency_s: {choice: [0.0, 0.01]}
        """))
    summary = run_sweep(spec, tmp_path / "out", client=client, progress=False)
    assert (summary.executed, summary.failed) == (3, 0)
    rows = pq.read_table(tmp_path / "out" / "results.parquet").to_pylist()
    assert [r["sample"] for r in rows] == [0, 1, 2]
    keys = ("controller.knowledge.focal_error_fraction", "cameras.latency_s")
    assert [{k: r[k] for k in keys} for r in rows] == draw_samples(spec, 4)
    text = write_report(tmp_path / "out").read_text()
    assert "## `controller.knowledge.focal_error_fraction` (drawn, 4 equal-count bins)" in text
    assert "## `cameras.latency_s`" in text
    assert (tmp_path / "out" / "draw__controller.knowledge.focal_error_fraction.png").exists()
    assert (tmp_path / "out" / "curve__cameras.latency_s.png").exists()
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    bins = report["draws"]["controller.knowledge.focal_error_fraction"]
    assert sum(b["cases"] for b in bins) == 3


def test_a_case_past_its_timeout_is_an_error_row_not_an_exception():
    (case,) = expand_cases(load_sweep_spec_text("base: defaults\nduration_s: 0.5\n"))
    outcome = run_case(case.scenario_yaml, timeout_s=1e-6)
    assert outcome["metrics"] is None
    assert outcome["error"].startswith("CaseTimeout: timed out after")
    assert "at t = 0.10 of 0.50 s simulated" in outcome["error"]


def load_sweep_spec_text(text, tmp_dir=None):
    import tempfile
    from pathlib import Path

    folder = Path(tmp_dir or tempfile.mkdtemp())
    return load_sweep_spec(_write(folder, text))


@pytest.mark.parametrize("text, message", [
    ("base: defaults\nsweeps: 3\n", "unknown to the schema"),
    ("base: defaults\naxes: {cameras.pixel_noise_stdpx: [0.3, 1.0]}\n",
     "axes.cameras.pixel_noise_stdpx = 0.3: --set 'cameras.pixel_noise_stdpx=0.3': "
     "cameras.pixel_noise_stdpx is unknown to the schema"),
    ("base: defaults\naxes: {cameras.latency_s: [0.0, 0.01, 0.5]}\n",
     "axes.cameras.latency_s = 0.5: cameras.latency_s = 0.5: must be in [0, cameras.period_s"),
    # Each value alone is valid; together they are not (latency below the camera period).
    ("base: defaults\naxes: {cameras.latency_s: [0.0, 0.02]}\n"
     "overrides: {cameras.period_s: 0.03}\n"
     "samples: 1\ndistributions: {cameras.period_s: {choice: [0.01]}}\n",
     "in both overrides and distributions"),
    ("base: defaults\naxes: {cameras.latency_s: [0.0, 0.02]}\n"
     "seeds: [1]\nsamples: 1\ndistributions: {cameras.period_s: {choice: [0.01]}}\n",
     "case (cameras.latency_s=0.02, cameras.period_s=0.01, seed 1): cameras.latency_s"),
    ("base: defaults\naxes: {cameras.kind: [pinhole, fisheye]}\n",
     "cameras.kind = 'fisheye': must be one of"),
    ("base: defaults\noverrides: {controller.gains.zz: 1}\n", "unknown to the schema"),
    ("base: no_such_scenario\n", "no scenario 'no_such_scenario'"),
    ("duration_s: 1\n", "needs base"),
    (None, "no sweep spec 'no_such_sweep'; bundled sweep specs: circle_monte_carlo"),
    ("base: defaults\naxes: {seed: [1, 2]}\n", "spec's own seeds field"),
    ("base: defaults\naxes: {cameras.latency_s: [0.0, 0.0]}\n", "repeats a value"),
    ("base: defaults\nsamples: 2\ndistributions: {cameras.latency_s: {uniform: [0.1, 0]}}\n",
     "low <= high"),
    ("base: defaults\nsamples: 2\ndistributions: {cameras.latency_s: {}}\n", "exactly one"),
    ("base: defaults\naxes: {cameras.latency_s: [0.0]}\nsamples: 1\n"
     "distributions: {cameras.latency_s: {choice: [0.0]}}\n", "in both axes and distributions"),
    ("base: defaults\nsamples: 1\ndistributions: {cameras.kind: {choice: [pinhole, fisheye]}}\n",
     "distributions.cameras.kind = fisheye: cameras.kind = 'fisheye': must be one of"),
])
def test_a_bad_spec_is_refused_before_anything_runs(text, message, tmp_path):
    with pytest.raises(SweepError, match=re.escape(message)):
        expand_cases(load_sweep_spec("no_such_sweep") if text is None
                     else load_sweep_spec_text(text, tmp_path))


def test_the_cli_refuses_a_bad_spec_with_one_line_and_writes_nothing(tmp_path, capsys):
    spec = _write(tmp_path, "base: defaults\naxes: {controller.gains.Kpp: [1.0, 2.0]}\n")
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "controller.gains.Kpp" in err
    assert not (tmp_path / "out").exists()


def test_monte_carlo_draws_are_seeded_shared_by_cells_and_in_range(tmp_path):
    spec = load_sweep_spec_text("""\
        base: defaults
        duration_s: 0.1
        seeds: [1, 2]
        axes: {cameras.pixel_noise_std_px: [0.3, 1.0]}
        samples: 3
        distributions:
          controller.knowledge.focal_error_fraction: {uniform: [-0.3, 0.3]}
          controller.knowledge.mass_scale: {normal: [1.3, 0.1]}
          cameras.latency_s: {choice: [0.0, 0.01]}
        """, tmp_path)
    cases = expand_cases(spec)
    assert len(cases) == 2 * 2 * 3 and len({c.case_hash for c in cases}) == 12
    assert draw_samples(spec, 1) == draw_samples(spec, 1) != draw_samples(spec, 2)
    focal = "controller.knowledge.focal_error_fraction"
    for seed in (1, 2):
        cells = [[c.values for c in cases if c.seed == seed
                  and c.values["cameras.pixel_noise_std_px"] == noise] for noise in (0.3, 1.0)]
        strip = [{k: v for k, v in d.items() if k != "cameras.pixel_noise_std_px"} for d in
                 cells[0]]
        assert strip == draw_samples(spec, seed)  # the same draws in both cells
        assert [d[focal] for d in cells[0]] == [d[focal] for d in cells[1]]
    for case in cases:
        assert -0.3 <= case.values[focal] <= 0.3
        assert case.values["cameras.latency_s"] in (0.0, 0.01)
        assert f"focal_error_fraction: {case.values[focal]!r}" in case.scenario_yaml
        assert f"seed: {case.seed}" in case.scenario_yaml


def test_an_axis_column_has_one_type():
    assert column_values([True, False]) == [True, False]
    assert column_values([1, 2.5, "1e-3"]) == [1.0, 2.5, 0.001]
    assert column_values(["paper", 1, True]) == ["paper", "1", "true"]


@pytest.mark.parametrize("name", sorted(p.stem for p in SWEEP_DIR.glob("*.yaml")))
def test_the_bundled_specs_load_by_name_and_their_values_are_valid(name):
    spec = load_sweep_spec(name)
    check_values(spec, [])
    assert spec.axes and spec.timeout_s > 0


def test_flatten_names_nested_metrics_by_dotted_paths():
    assert flatten({"a": 1, "b": [2, 3], "c": [{"d": None}], "e": []}) == {
        "a": 1, "b.0": 2, "b.1": 3, "c.0.d": None}
