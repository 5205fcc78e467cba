"""Monte Carlo campaigns: N dispersed runs of a scenario on a local process pool or on Ray.

`run_campaign(spec, runs, out, CampaignOptions(...))`:
1. checks DIR/campaign.json (the scenario, dispersions, seed and path of the campaign): a new
   folder gets one; `resume` continues a folder of the same campaign (any other is refused, and
   without `resume` a folder that already holds runs is refused, so no earlier result is lost);
2. runs every run i in 0..N-1 not yet in DIR/runs.jsonl on the engine: "local" (a process pool
   of `workers` processes) or "ray" (`ray.init(address)`: an existing cluster, or a local Ray
   instance of `workers` CPUs when no address is given). Each finished run is appended to
   runs.jsonl as one line and flushed to disk at once, so a campaign killed at any moment loses
   only the runs in flight, and `resume` redoes nothing finished (a torn last line is dropped).
   Runs are deterministic from (seed, i) (`rendezvous.workflows.campaign_run`), so the engine,
   the number of workers and the interruptions do not change the table;
3. at the end writes runs.csv (one row per run, by run number), summary.json (pass rate with its
   Wilson interval, P50/P95/P99/worst of each figure, the worst runs, errors, throughput),
   the pictures (histograms.png, cdf.png, polar.png, worst.png) and the folders of the worst k
   runs, flown again in full (DIR/worst/run-NNNNNN/, the `rendezvous fly` outputs): that they
   reproduce their rows is checked and reported in summary.json ("replay_mismatches").
A progress line shows the runs done, the failures and errors so far, runs per hour and the time left.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rendezvous.infra.errors import InputError
from rendezvous.infra.output import to_jsonable, write_json, write_text_atomic
from rendezvous.infra.progress import Progress
from rendezvous.workflows.campaign_run import (
    CHECK_NAMES,
    FIGURES,
    CampaignSpec,
    badness,
    run_one,
    write_run_folder,
)
from rendezvous.workflows.campaign_stats import summarize

FORMAT = "rendezvous.campaign/1"
ENGINES = ("local", "ray")
IDENTITY = "campaign.json"
STREAM = "runs.jsonl"
TABLE = "runs.csv"
SUMMARY = "summary.json"
PICTURES = ("histograms.png", "cdf.png", "polar.png", "worst.png")
# columns that depend on where and how fast a run went, not on (seed, i)
VOLATILE = ("worker",)


class CampaignError(RuntimeError):
    """The campaign could not run (engine, nominal plan): not a failed run."""


@dataclass(frozen=True)
class CampaignOptions:
    engine: str = "local"
    workers: int = 2
    address: str | None = None  # Ray cluster address (engine "ray")
    resume: bool = False
    keep_worst: int = 3
    pictures: bool = True
    quiet: bool = False
    source: str | None = None  # the scenario file, for messages and campaign.json


# ------------------------------------------------------------------------------------------------
# the folder


def identity(spec: CampaignSpec, source: str | None) -> dict[str, Any]:
    return to_jsonable({"format": FORMAT, "scenario_file": source, "seed": spec.seed,
                        "mavlink": spec.mavlink, "dispersions": spec.dispersions.to_dict(),
                        "fail_runs": list(spec.fail_runs), "scenario": spec.scenario.to_dict()})


def _check_folder(out: Path, spec: CampaignSpec, o: CampaignOptions) -> None:
    ident = identity(spec, o.source)
    path = out / IDENTITY
    if path.is_file():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            raise InputError(path, None, "unreadable campaign file: expected a campaign folder") from None
        if not o.resume:
            raise InputError(out, None, "already holds a campaign: --resume continues it, or give "
                                        "another --out")
        for key in ("format", "seed", "mavlink", "dispersions", "fail_runs", "scenario"):
            if old.get(key) != ident.get(key):
                raise InputError(path, key, "the folder holds another campaign (its "
                                            f"{key} differs): give another --out to run this one")
        return
    if out.exists() and any(out.iterdir()):
        raise InputError(out, None, "exists and is not a campaign folder: give another --out")
    write_json(path, ident)


def read_stream(out: Path, repair: bool = False) -> dict[int, dict[str, Any]]:
    """The finished runs in DIR/runs.jsonl by run number; a torn last line (a kill while it was
    being written) is ignored, and with `repair` cut off so that appending starts a fresh line."""
    path = out / STREAM
    if not path.is_file():
        return {}
    data = path.read_bytes()
    good = data.rfind(b"\n") + 1
    rows: dict[int, dict[str, Any]] = {}
    for line in data[:good].splitlines():
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except ValueError:
            continue
        rows[int(row["run"])] = row
    if repair and good < len(data):
        with open(path, "r+b") as f:
            f.truncate(good)
    return rows


class _Stream:
    def __init__(self, out: Path) -> None:
        self._f = open(out / STREAM, "a", encoding="utf-8")  # noqa: SIM115 - closed in close()

    def write(self, row: dict[str, Any]) -> None:
        self._f.write(json.dumps(to_jsonable(row), separators=(",", ":")) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()


# ------------------------------------------------------------------------------------------------
# engines: each yields the rows of `todo` as they finish

_SPEC: CampaignSpec | None = None


# One thread per worker in the numerical libraries: the runs are the parallelism, and two workers
# whose BLAS each spawn a thread per core slow each other down. Set before a worker starts (the
# libraries read it when they load), so a worker started by the forkserver or Ray gets it.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _init_worker(spec: CampaignSpec) -> None:
    global _SPEC
    _SPEC = spec


def _pool_run(i: int) -> dict[str, Any]:
    assert _SPEC is not None
    return run_one(_SPEC, i)


def _local(spec: CampaignSpec, todo: list[int], workers: int) -> Iterator[dict[str, Any]]:
    import concurrent.futures as cf
    import multiprocessing as mp

    for key, value in WORKER_ENV.items():
        os.environ.setdefault(key, value)  # before the forkserver starts
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("forkserver"),
                                initializer=_init_worker, initargs=(spec,)) as pool:
        pending: set[cf.Future] = set()
        queue = list(reversed(todo))
        try:
            while queue or pending:
                while queue and len(pending) < 2 * workers:
                    pending.add(pool.submit(_pool_run, queue.pop()))
                done, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                for fut in done:
                    yield fut.result()
        finally:
            for fut in pending:
                fut.cancel()


def _ray_run(spec: CampaignSpec, i: int) -> dict[str, Any]:
    return run_one(spec, i)


def _ray(spec: CampaignSpec, todo: list[int], workers: int, address: str | None
         ) -> Iterator[dict[str, Any]]:
    try:
        import ray
    except ImportError:
        raise CampaignError("--engine ray needs Ray: pip install -e '.[campaign]'") from None
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                  "logging_level": "ERROR", "configure_logging": False,
                                  "runtime_env": {"env_vars": dict(WORKER_ENV)}}
        if address:
            kwargs["address"] = address
        else:
            kwargs["num_cpus"] = workers
        try:
            ray.init(**kwargs)
        except Exception as exc:  # Ray gives its raylet 30 s to start: a busy machine may need more
            if "timed out during startup" not in str(exc):
                raise
            ray.shutdown()
            ray.init(**kwargs)
    try:
        window = 2 * max(workers, int(ray.cluster_resources().get("CPU", workers)))
        task = ray.remote(num_cpus=1, max_retries=0)(_ray_run)
        ref = ray.put(spec)
        queue = list(reversed(todo))
        pending: list[Any] = []
        try:
            while queue or pending:
                while queue and len(pending) < window:
                    pending.append(task.remote(ref, queue.pop()))
                done, pending = ray.wait(pending, num_returns=1)
                for r in done:
                    yield ray.get(r)
        finally:
            for r in pending:
                ray.cancel(r, force=True)
    finally:
        if started:
            ray.shutdown()


def engine_rows(spec: CampaignSpec, todo: list[int], o: CampaignOptions) -> Iterator[dict[str, Any]]:
    if o.engine == "ray":
        return _ray(spec, todo, o.workers, o.address)
    if o.engine != "local":
        raise InputError(None, "--engine", f"expected one of {ENGINES}, got {o.engine!r}")
    return _local(spec, todo, o.workers)


# ------------------------------------------------------------------------------------------------
# the campaign


def limits_of(spec: CampaignSpec) -> dict[str, float]:
    v = spec.scenario.verify
    return {"arrival_spread": v.arrival_spread, "formation_error": v.formation_error,
            "separation": v.separation if v.separation is not None else spec.scenario.separation,
            "obstacle_clearance": v.obstacle_clearance}


def nominal_plan(spec: CampaignSpec) -> CampaignSpec:
    """The spec with its nominal plan made (nominal mode), once for every run."""
    if spec.dispersions.mode != "nominal" or spec.nominal_plan is not None:
        return spec
    from dataclasses import replace

    from rendezvous.planner.hierarchy import PlanOptions, plan

    p = plan(spec.scenario, PlanOptions())
    if not p.converged:
        raise CampaignError(f"the nominal plan did not converge (status {p.status!r}): nothing flown")
    return replace(spec, nominal_plan=p)


def run_campaign(spec: CampaignSpec, runs: int, out: str | Path, options: CampaignOptions | None = None,
                 on_row: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Run (or resume) the campaign into `out`; returns the summary (see the module docstring)."""
    o = options or CampaignOptions()
    out = Path(out)
    if o.engine not in ENGINES:
        raise InputError(None, "--engine", f"expected one of {ENGINES}, got {o.engine!r}")
    _check_folder(out, spec, o)
    out.mkdir(parents=True, exist_ok=True)
    spec = nominal_plan(spec)
    done = read_stream(out, repair=True)
    todo = [i for i in range(runs) if i not in done]
    previous = sum(1 for i in done if i < runs)
    failed = sum(1 for i, r in done.items() if i < runs and not r.get("pass"))
    errors = sum(1 for i, r in done.items() if i < runs and r.get("status") == "error")
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    new = 0
    progress = Progress("campaign", quiet=o.quiet)
    if previous:
        progress.update(f"{previous}/{runs} runs already done in {out}", force=True)
    stream = _Stream(out)
    try:
        if todo:
            for row in engine_rows(spec, todo, o):
                stream.write(row)
                done[int(row["run"])] = row
                new += 1
                failed += not row.get("pass")
                errors += row.get("status") == "error"
                if on_row is not None:
                    on_row(row)
                el = time.perf_counter() - t0
                left = (len(todo) - new) * el / new
                progress.update(f"{previous + new}/{runs} runs, {failed} failed ({errors} errors), "
                                f"{3600 * new / el:.0f} runs/h, {left:.0f} s left")
    finally:
        stream.close()
        wall = time.perf_counter() - t0
        rows = [done[i] for i in sorted(done) if i < runs]
        write_table(out / TABLE, rows)
    progress.done(f"{len(rows)}/{runs} runs, {failed} failed ({errors} errors) in {wall:.0f} s")
    throughput = {"engine": o.engine, "workers": o.workers, "address": o.address,
                  "runs_this_session": new, "wall_s": wall,
                  "runs_per_hour": 3600 * new / wall if new and wall > 0 else None,
                  "load_average_before": list(load0), "load_average_after": list(os.getloadavg()),
                  "cpus": os.cpu_count()}
    return finish(spec, rows, out, o, throughput)


def finish(spec: CampaignSpec, rows: list[dict[str, Any]], out: Path, o: CampaignOptions,
           throughput: dict[str, Any]) -> dict[str, Any]:
    """summary.json, pictures and the worst runs' folders from the finished rows."""
    limits = limits_of(spec)
    summary = summarize(rows, FIGURES, limits, CHECK_NAMES)
    flown = [r for r in rows if r.get("status") == "flown"]
    ranked = sorted(flown, key=lambda r: (-badness(r, limits), r["run"]))
    worst = ranked[:max(0, o.keep_worst)]
    summary.update({"format": FORMAT, "scenario": spec.scenario.name, "scenario_file": o.source,
                    "seed": spec.seed, "mode": spec.dispersions.mode, "mavlink": spec.mavlink,
                    "limits": limits, "dispersions": spec.dispersions.to_dict(),
                    "worst_runs": [{"run": r["run"], "badness": badness(r, limits),
                                    "failed": r.get("failed", ""), "folder": f"worst/run-{r['run']:06d}"}
                                   for r in worst],
                    "errors_list": [{"run": r["run"], "error": r.get("error", "")}
                                    for r in rows if r.get("status") == "error"],
                    "not_flown_list": [{"run": r["run"], "error": r.get("error", "")}
                                       for r in rows if r.get("status") == "not_flown"],
                    "throughput": throughput})
    outcomes = _worst_folders(spec, worst, out, summary)
    write_json(out / SUMMARY, summary)
    if o.pictures and rows:
        from rendezvous.plots.campaign import plot_campaign, plot_worst

        plot_campaign(rows, summary, out)
        plot_worst(outcomes, out / "worst.png")
    return summary


def _worst_folders(spec: CampaignSpec, worst: list[dict[str, Any]], out: Path,
                   summary: dict[str, Any]) -> list[Any]:
    """Fly the worst runs again with their full outputs; check that they reproduce their rows."""
    root = out / "worst"
    keep = {f"run-{r['run']:06d}" for r in worst}
    if root.is_dir():
        for entry in root.iterdir():
            if entry.name not in keep:
                shutil.rmtree(entry, ignore_errors=True)
    mismatches, outcomes = [], []
    for r in worst:
        folder = root / f"run-{r['run']:06d}"
        row, outcome = write_run_folder(spec, r["run"], folder)
        outcomes.append((r["run"], outcome))
        for name in FIGURES:
            a, b = r.get(name), row.get(name)
            if (a is None) != (b is None) or (a is not None and not math.isclose(a, b, rel_tol=1e-9,
                                                                                  abs_tol=1e-9)):
                mismatches.append({"run": r["run"], "figure": name, "table": a, "replay": b})
    summary["replay_mismatches"] = mismatches
    return outcomes


def write_table(path: Path, rows: list[dict[str, Any]]) -> None:
    """runs.csv: one row per run, the columns in their first appearance order."""
    import csv
    import io

    cols: list[str] = []
    for r in rows:
        for k in r:
            if k not in cols and k != "traceback":
                cols.append(k)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_cell(r.get(k, "")) for k in cols])
    write_text_atomic(path, buf.getvalue())


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "" if not math.isfinite(v) else repr(v)
    return str(v)


def replay(spec: CampaignSpec, i: int, out: Path) -> dict[str, Any]:
    """Run i alone with its full `rendezvous fly` folder in `out`; returns its row."""
    spec = nominal_plan(spec)
    row, _ = write_run_folder(spec, i, out)
    return row
