"""Batches over the catalogue on Dask: one task per mission, results recorded as they finish.

The client plans (which missions still lack the result, by content hash and config),
submits one :func:`auvlog.fleet.tasks.run_mission` per mission to a ``dask.distributed``
cluster (a LocalCluster of processes by default, or ``scheduler`` for a running one whose
workers see the same file system) and records every outcome in the catalogue itself: only
the client process writes the DuckDB file. A mission that fails is recorded with its
one-line error and never stops the others; a worker that dies has its task rerun by the
scheduler (results are written atomically, so nothing half-written survives it); running
the same batch again does no work.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from auvlog.fleet.catalog import KINDS, RESULT_SUFFIX, Catalog
from auvlog.fleet.errors import CatalogError
from auvlog.fleet.tasks import MissionTask, StepOutcome, run_mission
from auvlog.provenance import sha256

Progress = Callable[[int, int, str, str], None]
"""``progress(done, total, mission_name, status)`` after each mission."""
OPTIONS = {"ingest": {}, "replay": {"smoother": True}, "fit": {}, "report": {"format": "html"}}
"""Options each kind runs with; part of its config hash."""


@dataclass
class BatchResult:
    """What a batch did: missions computed (ok / failed), skipped (already done), failures."""

    kind: str
    ok: int = 0
    failed: int = 0
    skipped: int = 0
    failures: list[tuple[str, str]] = field(default_factory=list)
    elapsed_s: float = 0.0
    workers: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "ok": self.ok, "failed": self.failed,
                "skipped": self.skipped, "elapsed_s": self.elapsed_s, "workers": self.workers,
                "failures": [{"mission": m, "error": e} for m, e in self.failures]}


def _digest(*parts: Any) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


def configs(mapping_path: str | None, vehicle_path: str,
            cache: dict[str, str] | None = None) -> dict[str, str]:
    """Config hash of every kind: ingest from the mapping's content, the others from the
    ingest config, the vehicle file's content and the kind's :data:`OPTIONS`."""
    cache = {} if cache is None else cache

    def file_hash(p: str | None) -> str:
        if p is None:
            return "none"
        if p not in cache:
            try:
                cache[p] = sha256(p)
            except OSError:
                cache[p] = "missing"
        return cache[p]

    ing = _digest("ingest", file_hash(mapping_path))
    veh = file_hash(vehicle_path)
    return {"ingest": ing, **{k: _digest(k, ing, veh, OPTIONS[k]) for k in KINDS[1:]}}


def plan(catalog: Catalog, kind: str, *, where: str | None = None,
         retry_failed: bool = False) -> tuple[list[MissionTask], list[StepOutcome], int, dict]:
    """The tasks a batch of ``kind`` needs: ``(tasks, outcomes to record now, skipped,
    names)``. A mission whose result exists (ok, its file present; or failed, unless
    ``retry_failed``) is skipped; one whose ingest failed gets a failed ``kind`` at once."""
    if kind not in KINDS:
        raise CatalogError(f"unknown batch kind {kind!r}, expected one of {', '.join(KINDS)}")
    missions = catalog.missions(where)
    rows = catalog.con.execute("SELECT sha256, kind, config, status, path, error FROM results") \
        .fetchall()
    done = {(sha, k, cfg): (st, path, err) for sha, k, cfg, st, path, err in rows}

    def settled(prev: tuple[str, str | None, str | None] | None) -> bool:
        if prev is None:
            return False
        if prev[0] == "ok":
            return prev[1] is not None and catalog.result_path(prev[1]).exists()
        return not retry_failed

    cache: dict[str, str] = {}
    tasks: list[MissionTask] = []
    now: list[StepOutcome] = []
    names: dict[str, str] = {}
    skipped = 0
    for m in missions.itertuples():
        sha = m.mission_id
        names[sha] = m.name
        mapping = m.mapping_path if isinstance(m.mapping_path, str) else None  # NULL: NaN
        cfg = configs(mapping, m.vehicle_path, cache)
        rel = {k: f"{k}/{sha[:16]}-{cfg[k][:8]}{RESULT_SUFFIX[k]}" for k in ("ingest", kind)}
        if kind != "ingest" and settled(done.get((sha, kind, cfg[kind]))):
            skipped += 1
            continue
        ing = done.get((sha, "ingest", cfg["ingest"]))
        outputs: dict[str, str] = {}
        if not settled(ing):
            outputs["ingest"] = rel["ingest"]
        elif ing is not None and ing[0] == "failed":
            if kind == "ingest":
                skipped += 1
            else:
                now.append(StepOutcome(sha, kind, cfg[kind], "failed", None,
                                       f"not ingested: {ing[2]}", None, 0.0))
            continue
        if kind != "ingest":
            outputs[kind] = rel[kind]
        if not outputs:
            skipped += 1
            continue
        tasks.append(MissionTask(
            sha256=sha, log_path=m.path, mapping_path=mapping,
            vehicle_path=m.vehicle_path, results_dir=str(catalog.results_dir.resolve()),
            ingested=rel["ingest"], outputs=outputs, configs=cfg))
    return tasks, now, skipped, names


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None) -> Iterator[Any]:
    """A ``distributed.Client``: to ``scheduler`` (an address) if given, else to a new
    LocalCluster of ``workers`` single-threaded processes (default 2), closed on exit."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except OSError as err:
            raise CatalogError(f"cannot reach the Dask scheduler ({err})",
                               field="--scheduler") from None
        with client:
            yield client
        return
    n = 2 if workers is None else int(workers)
    if n < 1:
        raise CatalogError("must be >= 1", field="--workers")
    # no statistical profiler in the workers (the dashboard's profile page): it cost a
    # campaign's workers 2 % of their CPU (bench_fleet)
    with dask.config.set({"distributed.worker.profile.enabled": False}), \
            LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                         dashboard_address=":0", silence_logs=logging.ERROR) as cluster, \
            Client(cluster) as client:
        yield client


def run_batch(catalog: Catalog, kind: str, *, where: str | None = None,
              scheduler: str | None = None, workers: int | None = None,
              retry_failed: bool = False, progress: Progress | None = None) -> BatchResult:
    """Compute ``kind`` (ingest, replay, fit, report) for every mission selected by
    ``where`` (SQL over the missions view, :func:`~auvlog.fleet.catalog.check_where`)
    that lacks it, one Dask task per mission; record each result as it finishes."""
    from distributed import as_completed

    t0 = time.perf_counter()
    tasks, now, skipped, names = plan(catalog, kind, where=where, retry_failed=retry_failed)
    result = BatchResult(kind=kind, skipped=skipped)
    total = len(tasks) + len(now)
    done = 0
    for o in now:
        _record(catalog, o, result, names)
        done += 1
        if progress:
            progress(done, total, names[o.sha256], o.status)
    if tasks:
        with dask_client(scheduler, workers) as client:
            result.workers = len(client.scheduler_info()["workers"])
            futures = {client.submit(run_mission, t, pure=False): t for t in tasks}
            for fut in as_completed(futures):
                task = futures[fut]
                try:
                    outcomes = fut.result()
                except Exception as err:  # a task lost with its workers (KilledWorker)
                    msg = f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
                    outcomes = [StepOutcome(task.sha256, k, task.configs[k], "failed", None,
                                            msg, None, 0.0) for k in task.outputs]
                for o in outcomes:
                    _record(catalog, o, result, names)
                done += 1
                if progress:
                    progress(done, total, names[task.sha256],
                             "failed" if any(o.status == "failed" for o in outcomes) else "ok")
        _remove_temporaries(catalog.results_dir, tasks)
    result.elapsed_s = time.perf_counter() - t0
    return result


def _record(catalog: Catalog, o: StepOutcome, result: BatchResult, names: dict[str, str]) -> None:
    catalog.record(o.sha256, o.kind, o.config, status=o.status, path=o.path, error=o.error,
                   summary=o.summary, elapsed_s=o.elapsed_s)
    if o.kind != result.kind:
        return
    if o.status == "ok":
        result.ok += 1
    else:
        result.failed += 1
        result.failures.append((names[o.sha256], o.error or ""))


def _remove_temporaries(root: Path, tasks: list[MissionTask]) -> None:
    """Remove the temporary files a killed worker left beside this batch's results."""
    for t in tasks:
        for rel in t.outputs.values():
            target = root / rel
            for tmp in target.parent.glob(f".{target.name}.*.tmp"):
                tmp.unlink(missing_ok=True)

