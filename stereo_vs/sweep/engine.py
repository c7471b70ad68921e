"""``stereo-vs sweep SPEC --out DIR``: every case of a sweep spec on Dask distributed.

::

    stereo-vs sweep SPEC --out DIR [--workers N | --scheduler tcp://HOST:PORT]
                         [--retry-failed] [--no-report] [--quiet]

``SPEC`` is a spec file (:mod:`stereo_vs.sweep.spec`) or the name of one in ``diagrams/sweeps/``.

One :class:`distributed.Client` either way: by default on a ``LocalCluster`` with one
single-threaded worker process per core (pydrake's ``MonteCarloSimulation`` would run our
Python systems serially), or on an existing cluster's scheduler. Each case runs in a worker as
an ordinary simulation (:func:`run_case`: its own Diagram, ``run_scenario`` and
``compute_metrics``); a case that raises or exceeds ``timeout_s`` becomes a row with its error,
and so does a case whose worker died.

``DIR`` holds:

- ``spec.yaml``: the spec of the last run;
- ``journal.jsonl``: one JSON row per finished case, appended and flushed as each one ends, so
  an interrupted sweep loses at most the cases that were running;
- ``results.parquet``: the current spec's rows (:data:`ROW_COLUMNS`, each fixed override, axis
  and draw as its own column, every metric of ``docs/metrics.md`` flattened:
  ``perturbations.0.time_s``), rewritten atomically every few seconds and at the end; its
  schema metadata ``stereo_vs.sweep`` holds the spec (JSON) for the report;
- ``report.md`` and PNGs (:mod:`stereo_vs.sweep.report`).

Resuming: a case whose ``case_hash`` (of its fully resolved scenario) has a row is skipped;
``--retry-failed`` runs the failed ones again. The key is the scenario, not the code: after
changing the simulation or the controller, sweep into a new folder.

Limits: the timeout is checked between 0.1 s chunks of simulated time, so a case stuck
while building its Diagram or inside one chunk is not interrupted; a worker that dies
(segfault, out of memory) loses its case to Dask's retry limit, then the case is a row
with a ``KilledWorker`` error.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
import traceback
from pathlib import Path

from stereo_vs.sweep.spec import Case, SweepError, SweepSpec, expand_cases, load_sweep_spec

#: The engine's columns, before the fixed overrides, axes, draws and metrics.
ROW_COLUMNS = ("case_hash", "seed", "sample", "error", "success", "case_wall_time_s",
               "case_cpu_time_s", "worker", "traceback", "scenario_yaml")

#: Seconds between two rewrites of results.parquet while the sweep runs (at least; at most
#: a tenth of the time goes to rewriting it: a large sweep rewrites it less often).
PARQUET_PERIOD_S = 5.0

#: The metrics whose negative minimum means the true arm touched something (docs/metrics.md).
CONTACT_KEYS = ("min_obstacle_distance_m", "min_self_distance_m", "min_table_clearance_m")


class CaseTimeout(TimeoutError):
    """A case ran past the spec's ``timeout_s``."""


def contact(metrics: dict) -> bool:
    """The true arm penetrated an obstacle, itself or the table (a clearance below zero)."""
    return any(metrics.get(k) is not None and metrics[k] < 0.0 for k in CONTACT_KEYS)


def success(metrics: dict | None) -> bool:
    """Success of a case: it ran, converged, without a non-finite value, without contact."""
    return bool(metrics is not None and metrics.get("converged") and
                not metrics.get("nan_detected") and not contact(metrics))


def flatten(metrics: dict, prefix: str = "") -> dict:
    """Nested dicts and lists as dotted columns: ``{"a": [{"b": 1}]}`` -> ``{"a.0.b": 1}``."""
    out = {}
    items = metrics.items() if isinstance(metrics, dict) else enumerate(metrics)
    for key, value in items:
        name = f"{prefix}{key}"
        if isinstance(value, (dict, list, tuple)):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def run_case(scenario_yaml: str, timeout_s: float = 0.0) -> dict:
    """One case, in the calling process: ``{"metrics", "error", "traceback", "wall_s",
    "cpu_s", "worker"}`` (``wall_s`` [s] from the call to the metrics, building included;
    ``cpu_s`` the process's CPU time over the same span: a ratio wall / cpu above 1 means
    the worker waited for a core).

    Never raises for a case's own failure: an exception while building or running the
    Diagram, or the wall-clock ``timeout_s`` (checked after every 0.1 s of simulated time;
    0: none), is returned as ``error`` (one line) and ``traceback``.
    """
    start, start_cpu = time.perf_counter(), time.process_time()
    try:
        from pydrake.common.yaml import yaml_load_typed

        from stereo_vs.metrics import compute_metrics
        from stereo_vs.scenario import Scenario, validate
        from stereo_vs.simulation import run_scenario

        scenario = validate(yaml_load_typed(schema=Scenario, data=scenario_yaml,
                                            defaults=Scenario()))

        def check_timeout(t_now: float, t_end: float) -> None:
            elapsed = time.perf_counter() - start
            if timeout_s > 0 and elapsed > timeout_s and t_now < t_end:
                raise CaseTimeout(f"timed out after {elapsed:.1f} s (timeout_s {timeout_s:g}) "
                                  f"at t = {t_now:.2f} of {t_end:.2f} s simulated")

        result = run_scenario(scenario, progress=check_timeout)
        metrics = compute_metrics(result.log, scenario, result.wall_time_s, result.sim_time_s)
        error = trace = None
    except Exception as e:  # a case's failure is its row, never the sweep's end
        metrics = None
        error = f"{type(e).__name__}: {' '.join(str(e).split())}"
        trace = traceback.format_exc()
    return {"metrics": metrics, "error": error, "traceback": trace,
            "wall_s": time.perf_counter() - start, "cpu_s": time.process_time() - start_cpu,
            "worker": _worker_address()}


def case_row(case: Case, outcome: dict) -> dict:
    """The results row of a case from :func:`run_case`'s outcome."""
    metrics = outcome["metrics"]
    row = {"case_hash": case.case_hash, "seed": case.seed, "sample": case.sample,
           "error": outcome["error"], "success": success(metrics),
           "case_wall_time_s": outcome["wall_s"], "case_cpu_time_s": outcome["cpu_s"],
           "worker": outcome["worker"],
           "traceback": outcome["traceback"], "scenario_yaml": case.scenario_yaml}
    row.update(case.values)
    if metrics is not None:
        row.update(flatten(metrics))
    return row


def _warm_up() -> None:
    """Imports the simulation on a worker before its first case (pydrake, the controller)."""
    import stereo_vs.simulation  # noqa: F401


class ResultsStore:
    """``DIR/journal.jsonl`` (appended per case) and ``DIR/results.parquet`` (atomic)."""

    def __init__(self, out: Path):
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.journal = self.out / "journal.jsonl"
        self.parquet = self.out / "results.parquet"
        self.rows = {}  # case_hash -> row, the last one wins
        for row in self._read_parquet() + self._read_journal():
            self.rows[row["case_hash"]] = row
        self._last_write = -math.inf
        self._period_s = PARQUET_PERIOD_S

    def _read_journal(self) -> list[dict]:
        if not self.journal.exists():
            return []
        rows = []
        for line in self.journal.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:  # a line torn by an interruption: that case reruns
                continue
        return rows

    def _read_parquet(self) -> list[dict]:
        if not self.parquet.exists():
            return []
        import pyarrow.parquet as pq

        rows = pq.read_table(self.parquet).to_pylist()
        return [{k: v for k, v in row.items() if v is not None or k in ROW_COLUMNS}
                for row in rows]

    def add(self, row: dict) -> None:
        with self.journal.open("a") as f:
            f.write(json.dumps(row, allow_nan=False) + "\n")
            f.flush()
            os.fsync(f.fileno())
        self.rows[row["case_hash"]] = row

    def write_parquet(self, cases: list[Case], spec: SweepSpec, force: bool = False) -> None:
        """The rows of ``cases`` (in their order) to results.parquet via a rename."""
        now = time.monotonic()
        if not force and now - self._last_write < self._period_s:
            return
        import pyarrow as pa
        import pyarrow.parquet as pq

        rows = [self.rows[c.case_hash] for c in cases if c.case_hash in self.rows]
        columns = {name: [] for name in ROW_COLUMNS}
        for name in list(spec.overrides) + list(spec.axes) + list(spec.distributions):
            columns[name] = []
        for row in rows:
            for name in row:
                columns.setdefault(name, [])
        arrays = {name: pa.array([row.get(name) for row in rows]) for name in columns}
        metadata = {"stereo_vs.sweep": json.dumps(dataclasses.asdict(spec))}
        table = pa.table(arrays).replace_schema_metadata(metadata)
        tmp = self.parquet.with_suffix(".parquet.tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, self.parquet)
        self._last_write = time.monotonic()
        self._period_s = max(PARQUET_PERIOD_S, 10.0 * (self._last_write - now))


def _client(workers: int | None, scheduler: str | None):
    """A Client on the given scheduler, or on a LocalCluster of single-threaded processes."""
    import logging

    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout=10), None
        except OSError as e:
            raise SweepError(f"cannot reach the Dask scheduler {scheduler}: {e}") from e
    cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                           processes=True, dashboard_address=":0",  # a free port
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


@dataclasses.dataclass
class SweepSummary:
    cases: int  # in the spec
    skipped: int  # already done before this run
    executed: int  # run now
    failed: int  # of the executed ones
    wall_s: float  # from the first dispatch to the last result


def run_sweep(spec: SweepSpec, out, workers: int | None = None, scheduler: str | None = None,
              retry_failed: bool = False, progress: bool = True, client=None) -> SweepSummary:
    """Runs every case of ``spec`` not yet in ``out``; returns what it did.

    ``client``: an existing :class:`distributed.Client` to use (``workers`` and ``scheduler``
    are then ignored; the caller closes it).
    """
    return run_sweeps([(spec, out)], workers, scheduler, retry_failed, progress, client)[0]


def run_sweeps(jobs, workers: int | None = None, scheduler: str | None = None,
               retry_failed: bool = False, progress: bool = True,
               client=None) -> list[SweepSummary]:
    """:func:`run_sweep` for several ``(spec, out)`` jobs on one client, all their cases
    submitted at once (in job order, so the first jobs finish first), so no worker idles
    between two specs; each job keeps its own folder (results, journal, resume) and summary.
    Every job's cases are expanded before anything runs (a bad spec fails them all)."""
    from tqdm import tqdm

    plans = []  # (spec, cases, store, todo, failed before this run)
    for spec, out in jobs:
        cases = expand_cases(spec)  # every scenario loaded: a bad key fails here
        store = ResultsStore(out)
        todo = [c for c in cases if c.case_hash not in store.rows
                or (retry_failed and store.rows[c.case_hash]["error"] is not None)]
        failed_before = sum(store.rows[c.case_hash]["error"] is not None for c in cases
                            if c.case_hash in store.rows and c not in todo)
        plans.append((spec, cases, store, todo, failed_before))
    for spec, _, store, _, _ in plans:
        (store.out / "spec.yaml").write_text(_spec_yaml(spec))
    failed = [0] * len(plans)
    ends = [None] * len(plans)
    start = time.perf_counter()
    total = sum(len(plan[1]) for plan in plans)
    if any(plan[3] for plan in plans):
        own = client is None
        cluster = None
        if own:
            client, cluster = _client(workers, scheduler)
        bar = tqdm(total=total, initial=total - sum(len(plan[3]) for plan in plans),
                   unit="case", file=sys.stderr, disable=not progress, desc="sweep")
        try:
            try:
                client.run(_warm_up)
            except Exception as e:  # e.g. a remote worker without stereo_vs installed
                raise SweepError(f"the Dask workers cannot import the simulation: "
                                 f"{type(e).__name__}: {' '.join(str(e).split())}") from e
            from distributed import as_completed

            futures = {}
            for k, (spec, _, _, todo, _) in enumerate(plans):
                for c in todo:
                    futures[client.submit(run_case, c.scenario_yaml, spec.timeout_s,
                                          key=f"case-{c.case_hash}", pure=False)] = (k, c)
            start = time.perf_counter()
            for future in as_completed(futures):
                k, case = futures[future]
                spec, cases, store = plans[k][:3]
                if future.status == "finished":
                    outcome = future.result()
                else:  # the worker died (KilledWorker), the task was lost or cancelled
                    outcome = _lost_case(future)
                store.add(case_row(case, outcome))
                failed[k] += outcome["error"] is not None
                ends[k] = time.perf_counter()
                bar.set_postfix(failed=sum(p[4] for p in plans) + sum(failed),
                                remaining=bar.total - bar.n - 1, refresh=False)
                bar.update(1)
                store.write_parquet(cases, spec)
                future.release()
        finally:
            bar.close()
            for spec, cases, store, _, _ in plans:
                store.write_parquet(cases, spec, force=True)
            if own:
                client.close()
                if cluster is not None:
                    cluster.close()
    else:
        for spec, cases, store, _, _ in plans:
            store.write_parquet(cases, spec, force=True)
    return [SweepSummary(len(cases), len(cases) - len(todo), len(todo), failed[k],
                         ends[k] - start if ends[k] is not None else 0.0)
            for k, (_, cases, _, todo, _) in enumerate(plans)]


def _lost_case(future) -> dict:
    """The outcome of a case whose future failed outside :func:`run_case`."""
    try:
        e = future.exception()
    except BaseException as cancelled:  # CancelledError: exception() raises it
        e = cancelled
    return {"metrics": None, "traceback": None, "wall_s": None, "cpu_s": None, "worker": None,
            "error": f"{type(e).__name__}: {' '.join(str(e).split())}"}


def _worker_address() -> str | None:
    """The Dask worker running this call, or None outside a worker."""
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return None


def _spec_yaml(spec: SweepSpec) -> str:
    from pydrake.common.yaml import yaml_dump_typed

    return yaml_dump_typed(spec)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``sweep`` command's arguments (the ``stereo-vs`` CLI calls this)."""
    parser.add_argument("spec", help="sweep spec YAML (stereo_vs/sweep/spec.py), or the name "
                        "of a bundled one (diagrams/sweeps/)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR",
                        help="results folder (a rerun resumes it)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="N",
                       help="local worker processes (default: one per core)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="an existing Dask scheduler, e.g. tcp://HOST:8786")
    parser.add_argument("--retry-failed", action="store_true",
                        help="run again the cases whose row has an error")
    parser.add_argument("--no-report", action="store_true", help="skip sweep-report at the end")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args) -> int:
    """``stereo-vs sweep``: runs the spec, then writes the report."""
    if args.workers is not None and args.workers < 1:
        raise SweepError("--workers must be >= 1")
    try:
        import distributed  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError as e:
        raise SweepError(f"stereo-vs sweep needs the sweep extra (pip install -e '.[sweep]'): "
                         f"{e}") from e
    spec = load_sweep_spec(args.spec)
    summary = run_sweep(spec, args.out, workers=args.workers, scheduler=args.scheduler,
                        retry_failed=args.retry_failed,
                        progress=not args.quiet and sys.stderr.isatty())
    print(f"sweep: {summary.cases} cases, {summary.skipped} already done, "
          f"{summary.executed} run ({summary.failed} failed) in {summary.wall_s:.1f} s; "
          f"results in {Path(args.out) / 'results.parquet'}")
    if not args.no_report:
        from stereo_vs.sweep.report import write_report

        print(f"report: {write_report(args.out)}")
    return 0
