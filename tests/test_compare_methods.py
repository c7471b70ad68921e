"""benchmarks/compare_methods.py's machinery on a tiny grid: the sweeps run through the engine
on a real LocalCluster, the summary counts every case, the generated docs hold the headline
and reach tables and their PNGs, and a rerun runs nothing new."""

import dataclasses
import importlib.util
import json
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _module():
    spec = importlib.util.spec_from_file_location("compare_methods",
                                                  ROOT / "benchmarks" / "compare_methods.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up by name
    spec.loader.exec_module(module)
    return module


cm = _module()


def test_the_start_postures_are_seeded_inside_the_box_and_in_reach():
    starts = cm.reach_starts(3)
    assert starts == cm.reach_starts(3)  # the same seed, the same postures
    assert starts != cm.reach_starts(3, seed=cm.REACH_SEED + 1)
    low, high = cm.REACH_BOX_DEG
    for q in starts:
        assert all(lo <= v <= hi for v, lo, hi in zip(q[:3], low, high, strict=True))


def test_the_conditions_vary_one_knob_at_a_time_around_the_nominal_case():
    names = [n for n, _ in cm.conditions(cm.Plan())]
    assert names[:2] == ["headline", "nominal"] and len(set(names)) == len(names)
    for name, overrides in cm.conditions(cm.Plan())[2:]:
        changed = [k for k in cm.NOMINAL if overrides[k] != cm.NOMINAL[k]]
        assert len(changed) == 1, name


@pytest.mark.slow
def test_the_comparison_runs_summarises_and_writes_its_docs(tmp_path):
    knob = dataclasses.replace(cm.KNOBS[3], values=(10.0, 45.0), shown=("10", "45"))
    plan = cm.Plan(methods=("paper", "pbvs"), orientations=("prior",), seeds=(1,),
                   knob_methods=("paper", "pbvs"), reach_methods=("paper", "pbvs"),
                   circle_duration_s=0.3, circle_window_s=0.2, knobs=(knob,), reach_starts=1,
                   reach_duration_s=0.3, reach_window_s=0.2)
    out, results, docs = tmp_path / "sweeps", tmp_path / "results", tmp_path / "docs"
    summary = cm.generate(plan, out, results, docs, workers=2, command="test")

    cases_per_sweep = len(plan.methods) * len(plan.orientations) * len(plan.seeds)
    assert set(summary["circle"]) == {"headline", "nominal", "prior_rotation_error_deg__45"}
    for per_method in summary["circle"].values():
        assert set(per_method) == {"paper/prior", "pbvs/prior"}
        assert all(s["cases"] == len(plan.seeds) and s["failed_to_run"] == 0
                   for s in per_method.values())
    for s in summary["reach"].values():
        assert s["runs"] == 1 and s["reached"] + s["short"] + s["failed"] == 1
    assert summary["timing"]["sweeps"]["nominal"]["executed"] == cases_per_sweep
    assert set(summary["gains"]) == set(plan.methods)

    table = pq.read_table(results / "compare_methods.parquet")
    assert table.num_rows == 4 * cases_per_sweep  # three circle sweeps and the reach
    assert json.loads((results / "compare_methods.json").read_text())["circle"]
    text = (docs / "benchmarks.md").read_text()
    assert "## Headline" in text and "## Static-target reach" in text
    assert "| paper | prior | 1/1 |" in text or "| paper | prior | 0/1 |" in text
    for png in ("benchmarks_prior_rotation_error_deg.png",):
        assert (docs / png).stat().st_size > 0 and f"]({png})" in text

    again = cm.generate(plan, out, results, docs, workers=2, command="test")
    assert all(s["executed"] == 0 for s in again["timing"]["sweeps"].values())
