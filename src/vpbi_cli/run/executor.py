"""Running a plan: batches of scenarios on an executor, each batch written as its own
Parquet part by the process that solved it; the client keeps the manifest.

Executors:
- ``local`` (default): in this process (workers = 1; the compiled kernels thread over a
  batch's scenarios, and two batches are in flight where two fit the memory limit:
  _overlapped) or in N spawned processes with one thread each;
- ``dask``: a Dask distributed cluster (an existing scheduler, or a LocalCluster of N
  worker processes). Optional: ``pip install 'vpbi[dask]'``. Workers must see the results
  folder (a shared file system for a remote cluster).

Memory is bounded by the batch size (times the batches in flight), not the grid: a batch
is described by its index range and rebuilt from the grid where it is solved, results go
straight to disk, and the final merge streams the parts row group by row group.
"""

from __future__ import annotations

import collections
import contextlib
import gc
import math
import os
import sys
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import __version__
from ..study.build import resolved_case_dict
from ..study.grid import Grid
from ..study.readers import (DataFileChanged, changed_message, changes_seen, file_sha256,
                             pin, watch_changes)
from ..study.checks import LIMITS
from ..study.schema import CaseError
from .plan import (Plan, batch_items, batch_memory, batch_records, check_batch_memory,
                   fitting_batch_size)
from .columns import summary_units
from .solve import solve_points
from .tables import rows_table
from ..study.points import study_for
from .store import (SUMMARY, BadPart, EnvironmentFault, IntegrityError, ResultStore,
                    read_checked,
                    parquet_from, run_stamp, stamped, with_units)

EXECUTORS = ("local", "dask")


@dataclass(frozen=True)
class BatchTask:
    """Everything a worker needs to solve one batch and write its parts (small, picklable)."""

    batch: int
    start: int  # first scenario (case_id)
    stop: int  # one past the last
    grid: Grid
    numbering: object  # Plan.numbering: case_id -> (grid point, realisation)
    base_raw: dict
    base_dir: str
    file: str
    out_dir: str
    units: dict
    single_thread: bool = False
    stamp: str = ""  # the run's case + data fingerprint, written into every part
    data_files: tuple = ()  # (path, SHA-256) the case reads: checked before solving
    run_id: str = ""  # the run's id, written into every part (a part of another is not used)
    points: object = None  # study/points.Points: the resolved records of the batch's points


def run_batch(task: BatchTask, on_solved=None) -> dict:
    """Solve one batch and write parts/histories (and a stream's parts/vehicles) then
    parts/summary. Returns {batch, rows,
    failed, run, parts}: ``parts`` the record of each part written (SHA-256, rows, size),
    which the run checks the files against and keeps in its manifest; no results go back.
    ``on_solved(fraction)``: called as parts of the batch are solved (a progress bar)."""
    if task.single_thread:
        import numba

        numba.set_num_threads(1)  # processes share the cores; no threads inside each
    pin(dict(task.data_files))  # this batch uses the content the run started with
    _check_data_files(task)
    study = study_for(task.base_raw, task.grid, task.file, task.base_dir)
    items = batch_items(study, task.points, task.numbering, task.start, task.stop)
    watch_changes()
    drawn = [] if study.case.stream is not None else None
    rows, hist = solve_points(study, task.points, items, on_solved, vehicles=drawn)
    changed = changes_seen()
    if changed:  # a row failed on it, maybe under another message: nothing is written
        raise DataFileChanged(changed[0])
    store = ResultStore(Path(task.out_dir))
    parts = {"histories": None}
    if hist is not None:
        parts["histories"] = store.write_part(
            "histories", task.batch,
            stamped(with_units(hist, {}, "history"), task.stamp, task.run_id))
    if drawn is not None:
        parts["vehicles"] = store.write_part(
            "vehicles", task.batch,
            stamped(with_units(rows_table(drawn), {}, "vehicles"), task.stamp, task.run_id))
    table = with_units(rows_table(rows), task.units)
    # (a worker process does not keep its parts: only the run's own process merges)
    parts["summary"] = store.write_part("summary", task.batch,
                                        stamped(table, task.stamp, task.run_id),
                                        keep=not task.single_thread)
    failed = sum(1 for r in rows if r["status"] != "ok")
    return {"batch": task.batch, "rows": len(rows), "failed": failed, "run": task.run_id,
            "parts": parts}


def _check_data_files(task: BatchTask) -> None:
    """The data files still hold what the run started with (an edit mid-run would mix
    roads or materials between batches)."""
    for path, sha in task.data_files:
        now = file_sha256(Path(path))
        if now != sha:
            raise DataFileChanged(changed_message(path, sha, now))


def _worker_start(parent: int) -> None:
    """A spawned worker ends when the run that started it does: a worker left running by a
    killed run would go on writing parts into a folder that the next run may be using (its
    parts are refused by their run id, but the worker also holds memory and cores).
    Linux: the kernel kills it as its parent dies (PR_SET_PDEATHSIG); elsewhere, and in
    case the parent died before that was set, a thread watches the parent's pid."""
    import signal

    if os.getppid() != parent:
        os._exit(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the run hears Ctrl-C and stops us
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
        if os.getppid() != parent:  # died between the check above and prctl
            os._exit(1)

    def watch():
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="vpbi-parent-watch", daemon=True).start()


PARENT_POLL_S = 0.5


def _worker_lost() -> EnvironmentFault:
    """A worker process died under the run (killed by the system for memory, or by a
    signal): the machine's doing, and the batches saved so far are kept."""
    import errno

    return EnvironmentFault(errno.ECHILD, "a worker process of the run died (killed by the "
                            "system for memory, or by a signal)", "the run's workers",
                            "check the machine's memory (fewer --workers, a smaller "
                            "--batch-size), then --resume")


def _stop_workers(pool) -> None:
    """Terminate a process pool's workers (SIGTERM): a batch they were solving is dropped
    before its parts are written (parts are written whole or not at all)."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        with contextlib.suppress(OSError, ValueError, AttributeError):
            proc.terminate()


def _run_batch_in_process(task: BatchTask) -> dict:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    global _FROZEN
    if not _FROZEN:  # the worker's modules, once (as cli.run does; later, a batch's
        gc.freeze()  # garbage would be kept too)
        _FROZEN = True
    return run_batch(task)


_FROZEN = False  # this worker process has frozen its start-up objects (gc.freeze)


# ------------------------------------------------------------------------- executors

def _local(tasks, workers, record, partial=None, in_flight=1):
    """The batches in this process (in_flight at a time: _overlapped), or in ``workers``
    spawned ones; ``partial(fraction)`` hears how far a batch solved in this process has
    got."""
    if workers > 1 and len(tasks) > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed
        from concurrent.futures.process import BrokenProcessPool

        ex = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                 initializer=_worker_start, initargs=(os.getpid(),))
        try:
            futs = [ex.submit(_run_batch_in_process, t) for t in tasks]
            for fut in as_completed(futs):
                try:
                    meta = fut.result()
                except BrokenProcessPool:
                    raise _worker_lost() from None
                record(meta)
        except BaseException:
            # Ctrl-C or an error: the workers (which ignore SIGINT, so that a Ctrl-C in the
            # terminal prints no traceback of theirs) are stopped now, not after their batch
            _stop_workers(ex)
            raise
        finally:
            ex.shutdown(wait=True, cancel_futures=True)
    elif in_flight > 1 and len(tasks) > 1:
        _overlapped(tasks, record, partial, in_flight)
    else:
        for t in tasks:
            record(run_batch(t, partial))


IN_FLIGHT = 2  # batches one process works on at once where memory allows (_overlapped)


def _overlapped(tasks, record, partial, in_flight):
    """The batches in this process, in_flight at a time on threads, recorded in order.
    Why: a batch is Python work (building the scenarios, packing, the metrics, writing) on
    one core around the compiled kernels, which release the GIL and run on every core; with
    a second batch in flight, the Python of one runs while the other's kernels do, and the
    cores do not wait for each other at each batch's start and end. Batches are independent (their own scenarios, parts and rows), so the
    results are the same. On an error or Ctrl-C (which only this thread hears) core/jit.STOP
    is set: the batches in flight stop at their next kernel task, before writing anything
    (one already past its kernels finishes, writes and is recorded), and the error is raised
    once they have; no batch is started after a failed one. A first run's first batch (no
    kernel compiled yet) runs alone on this thread, where Ctrl-C stops its compile; once
    one kernel is, the batches overlap from the start (a kernel that a later batch is the
    first to need compiles on its thread: with "any kernel uncompiled", every run of a
    quarter-car grid, which never compiles the general kernel, solved its first batch
    alone). A batch is started once the one before it has its
    kernels running (or is done): two batches setting up at once share the GIL, and the
    first kernel started twice as late. The progress callback hears the oldest batch in
    flight (the one recorded next)."""
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor

    import numba

    from ..core import jit, solver

    if all(solver._uncompiled(k) for k in solver.KERNELS):
        record(run_batch(tasks[0], partial))
        tasks = tasks[1:]
    threads = numba.get_num_threads()  # this thread's setting; each thread has its own
    oldest = [None]

    def solve(task, running):
        def report(fraction):
            running.set()  # its kernels have started: the next batch may set up
            if partial is not None and task.batch == oldest[0]:
                partial(fraction)

        numba.set_num_threads(threads)
        return run_batch(task, report)

    pool = ThreadPoolExecutor(in_flight)
    todo, flying = iter(tasks), deque()
    running = threading.Event()
    running.set()
    try:
        for task in todo:
            running.wait()
            if any(f.done() and f.exception() is not None for _, f in flying):
                break  # raised below, before another batch starts
            running = threading.Event()
            fut = pool.submit(solve, task, running)
            # set once the batch is done too (one that never reports), and only after its
            # future holds the result or error, which the check above then sees
            fut.add_done_callback(lambda _f, ev=running: ev.set())
            flying.append((task.batch, fut))
            if len(flying) == in_flight:
                _record_oldest(flying, oldest, record)
        while flying:
            _record_oldest(flying, oldest, record)
    except BaseException:
        jit.STOP.set()
        _join(pool)
        # batches that finished as the error came are on disk: recorded, so the manifest
        # (and an interrupted run's "N of M batches are saved") counts them
        for _, fut in flying:
            if fut.done() and not fut.cancelled() and fut.exception() is None:
                with contextlib.suppress(BaseException):
                    record(fut.result())
        raise
    finally:
        _join(pool)
        jit.STOP.clear()


def _record_oldest(flying, oldest, record) -> None:
    """Wait for the oldest batch in flight and record it; it leaves ``flying`` only once
    solved, so a Ctrl-C during the wait finds it there (and records it if it finished)."""
    oldest[0] = flying[0][0]
    meta = flying[0][1].result()
    flying.popleft()
    record(meta)


def _join(pool) -> None:
    """Wait for the pool's threads, dropping the tasks not started; a second Ctrl-C still
    waits (the batches in flight stop within one kernel task once STOP is set)."""
    while True:
        try:
            pool.shutdown(wait=True, cancel_futures=True)
            return
        except KeyboardInterrupt:
            continue


@contextlib.contextmanager
def _dask_client(workers: int, scheduler: str | None):
    """A client of the given scheduler, or of a LocalCluster of ``workers`` processes;
    opened before anything is written, so a missing Dask or an unreachable scheduler
    leaves no results folder behind."""
    try:
        import logging

        from distributed import Client, LocalCluster
    except ImportError:
        raise CaseError("--executor dask needs Dask distributed, which is not installed: "
                        "pip install 'vpbi[dask]'") from None
    cluster = None
    try:
        if scheduler:
            client = Client(scheduler, timeout="20s")
        else:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.ERROR)
            client = Client(cluster)
    except (OSError, ValueError, TypeError, TimeoutError) as exc:
        # OSError/TimeoutError: nothing listens there; ValueError/TypeError: not an address
        if cluster is not None:
            cluster.close()
        raise CaseError(f"--scheduler {scheduler}: cannot reach the Dask scheduler: "
                        f"{exc} (expected an address such as tcp://HOST:8786)") from None
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _dask(client, tasks, record):
    from distributed import as_completed

    tag = uuid.uuid4().hex[:8]
    futs = [client.submit(run_batch, t, key=f"vpbi-{tag}-batch-{t.batch}", pure=False,
                          retries=1) for t in tasks]
    try:
        for fut in as_completed(futs):
            try:
                meta = fut.result()
            except Exception as exc:  # noqa: BLE001
                if type(exc).__name__ == "KilledWorker":  # distributed's, without its import
                    raise _worker_lost() from None
                raise
            record(meta)
    except BaseException:
        # tasks not started are dropped; one already running may still write its parts,
        # which no later run takes for its own (they name this run's id)
        client.cancel(futs)
        raise


# ------------------------------------------------------------------------- running

@dataclass
class RunOutcome:
    out_dir: Path
    n_scenarios: int
    n_failed: int
    failures: list
    wall_time: float
    batches: int
    skipped_batches: int
    rows: dict


def run_plan(plan: Plan, out_dir: Path, overwrite=False, resume=False, workers=1,
             batch_size=None, progress=None, executor="local", scheduler=None,
             force=False) -> RunOutcome:
    """Solve the plan into ``out_dir``. ``batch_size`` None: the manifest's on --resume,
    else default_batch_size's. Everything the user can get wrong is checked (CaseError)
    before anything is written; the folder is locked while the run uses it."""
    if executor not in EXECUTORS:
        raise CaseError(f"--executor {executor}: allowed: {', '.join(EXECUTORS)}")
    if scheduler and executor != "dask":
        raise CaseError("--scheduler needs --executor dask")
    out_dir = Path(out_dir)
    store = ResultStore(out_dir)
    resolved = resolved_case_dict(plan.loaded)
    # folder errors first (no cluster started for them), then the cluster, then writing
    man = store.check(overwrite, resume, resolved, plan.data_files)
    if batch_size is None:
        batch_size = int((man or {}).get("batch_size",
                                         default_batch_size(plan, workers, executor)))
    check_batch_memory(plan, batch_size, force)
    # no more worker processes (local or a LocalCluster) than there are batches
    workers = max(1, min(workers, math.ceil(plan.n_scenarios / batch_size)))
    opened = (_dask_client(workers, scheduler) if executor == "dask"
              else contextlib.nullcontext())
    with opened as client, store.lock() as lock:
        return _run(plan, store, resolved, overwrite, resume, workers, batch_size, progress,
                    executor, client, lock)


# scenarios per batch unless --batch-size (default_batch_size: which, and why)
DEFAULT_BATCH = 512  # one process, where two such batches fit the memory limit
SMALL_BATCH = 256  # several processes or Dask, or where two batches of 512 do not fit


def default_batch_size(plan: Plan, workers: int = 1, executor: str = "local") -> int:
    """Scenarios per batch when the user gives none. One local process: DEFAULT_BATCH
    where two such batches fit the memory limit (IN_FLIGHT, _overlapped). Why 512: the lane
    kernel runs a group of 32 scenarios to its longest, and a batch of few grid points has
    gaps between their step counts, fewer in a larger batch (a batch of 1000 keeps too few
    in flight). Otherwise SMALL_BATCH, or fewer where memory asks
    (plan.fitting_batch_size): several processes need a batch each (no more workers run
    than there are batches), and a process that holds only one batch at a time is better
    served by two smaller ones in flight."""
    if workers == 1 and executor == "local" and _in_flight(plan, DEFAULT_BATCH) > 1:
        return max(1, min(DEFAULT_BATCH, plan.n_scenarios))
    return fitting_batch_size(plan, SMALL_BATCH)


def _in_flight(plan: Plan, batch_size: int) -> int:
    """Batches one process works on at once (_overlapped): IN_FLIGHT where that many of
    this size fit the memory limit the batch size is chosen under, else 1."""
    mem = batch_memory(plan, min(batch_size, plan.n_scenarios))
    return IN_FLIGHT if IN_FLIGHT * mem <= LIMITS["batch_memory_bytes"][0] else 1


def _run(plan, store, resolved, overwrite, resume, workers, batch_size, progress, executor,
         client, lock):
    import tomli_w

    t0 = time.time()
    loaded = plan.loaded
    out_dir = store.root
    man = store.prepare(overwrite, resume, resolved, plan.data_files)
    n = plan.n_scenarios
    n_batches = math.ceil(n / batch_size)
    histories = loaded.case.output.histories
    # the parts beside each batch's summary (store.TABLES)
    extra = tuple(kind for kind, on in (("histories", histories),
                                        ("vehicles", loaded.case.stream is not None)) if on)
    if resume and man and man.get("batch_size", batch_size) != batch_size:
        raise CaseError(f"{out_dir}: cannot resume with --batch-size {batch_size}: the run "
                        f"was started with {man['batch_size']} (leave --batch-size out)")
    units = summary_units(plan.grid.columns)

    def bounds(b):
        return b * batch_size, min((b + 1) * batch_size, n)

    if resume and man.get("status") == "complete" and (
            not store.verify_tables(man) if man.get("run_id") else
            store.legacy_complete(n, histories)):
        store.remove_parts(man)  # left by a clean-up that was cut short
        return _outcome(out_dir, n, n_batches, n_batches, t0, man.get("rows", {}),
                        (man.get("tables") or {}).get(SUMMARY))
    stamp = run_stamp(resolved, plan.data_files)
    run_id = uuid.uuid4().hex
    runs = [r for r in man.get("runs", []) if man.get("run_id")] + [run_id]
    # the parts of earlier runs of this folder that are still as recorded (the rest, and
    # every part of a manifest written before parts were recorded, is solved again)
    parts = {}
    for key, rec in (man.get("parts") or {}).items():
        b = int(key)
        if store.verify_batch(b, *bounds(b), extra, stamp, rec, runs) is not None:
            parts[b] = rec
    manifest = {
        "tool": "vpbi",
        "version": __version__,
        "case_file": str(loaded.path),
        "case_sha256": loaded.sha256,
        "data_files": plan.data_files,
        "resolved_case": resolved,
        # what solver.dt / bridge.modes = "auto" became: [min, max] over the grid (each
        # scenario's own values are the summary columns dt and modes)
        "auto_resolved": {k: list(v) for k, v in plan.resolved.items()},
        # a sampling design's inputs are recorded by the design (their values are the
        # summary's columns, and follow from the design and its seed)
        "grid": {"axes": {a.name: [list(v) if len(v) > 1 else v[0] for v in a.values]
                          for a in plan.grid.axes[:len(plan.grid.axes) - plan.grid.sample]},
                 **({"sample": plan.grid.design.record()} if plan.grid.design else {}),
                 "combine": plan.grid.combine, "points": plan.grid.size,
                 "realizations": plan.realizations,
                 "realizations_label": plan.realizations_label, "scenarios": n},
        "batch_size": batch_size,
        "batches_total": n_batches,
        "batches_done": sorted(parts),
        "executor": executor,
        "started": man.get("started", time.strftime("%Y-%m-%dT%H:%M:%S%z")),
        "timings": man.get("timings", {}),
        "status": "running",
        "run_id": run_id,
        "runs": runs,
        "parts": {str(b): parts[b] for b in sorted(parts)},
    }
    if lock.stale:
        manifest["stale_lock_taken_over"] = lock.stale
    # the manifest first: it is what marks the folder as vpbi's, and it names this run
    # before any part of it is written
    store.write_manifest(manifest, lock)
    store.write_case_toml(tomli_w.dumps(resolved))

    def task(b):
        start, stop = bounds(b)
        return BatchTask(b, start, stop, plan.grid, plan.numbering, plan.base_raw,
                         str(loaded.base_dir), str(loaded.path), str(out_dir), units,
                         single_thread=(workers > 1 or executor == "dask"), stamp=stamp,
                         data_files=tuple(plan.data_files.items()), run_id=run_id,
                         points=batch_records(plan, start, stop))

    shown = [0.0]  # the furthest the progress callback was told (it never goes back)
    told = threading.Lock()  # partial is called from the threads of batches in flight

    def record(meta):
        # its parts read back against what the worker says it wrote, and against the
        # plan, now, while other batches run; a part of another run (a worker of a killed
        # run still writing) or damaged is removed and its batch solved again below
        b = meta["batch"]
        rec = {"run": meta.get("run"), **(meta.get("parts") or {})}
        if store.verify_batch(b, *bounds(b), extra, stamp, rec, {run_id}) is None:
            return
        parts[b] = rec
        manifest["parts"][str(b)] = rec
        manifest["batches_done"] = sorted(parts)
        store.write_manifest(manifest, lock)
        if progress:
            with told:
                shown[0] = max(shown[0], len(parts))
                progress(len(parts), n_batches)

    def partial(fraction):
        # a batch being solved in this process, part way: a bar that moves within a batch
        # (progress gets a count of batches that is not whole); with two batches in flight
        # the later one may report less than the earlier did, which is not shown
        with told:
            now = len(parts) + min(fraction, 0.999)
            if now > shown[0]:
                shown[0] = now
                progress(now, n_batches)

    def forget(batches):
        for b in batches:
            parts.pop(b, None)
            manifest["parts"].pop(str(b), None)
        manifest["batches_done"] = sorted(parts)
        shown[0] = len(parts)  # those batches are solved again: the bar goes back to them

    in_flight = _in_flight(plan, batch_size)
    t_solve = time.time()
    todo = [b for b in range(n_batches) if b not in parts]
    skipped = n_batches - len(todo)
    solved = collections.Counter()  # times each batch was handed out to be solved
    tables = None
    while tables is None:
        again = [b for b in todo if solved[b] >= SOLVE_TRIES]
        if again:
            raise IntegrityError(f"{out_dir}: batches {again[:10]} have no complete parts "
                                 f"after being solved {SOLVE_TRIES} times")
        solved.update(todo)
        tasks = [task(b) for b in todo]
        if tasks:
            if client is not None:
                _dask(client, tasks, record)
            else:
                _local(tasks, min(workers, len(tasks)), record,
                       partial if progress else None, in_flight)
        # a part found wrong as it was recorded, or changed on disk since: solved again
        bad = store.bad_parts(parts, extra)
        forget(bad)
        todo = [b for b in range(n_batches) if b not in parts]
        if todo:
            if bad:
                store.write_manifest(manifest, lock)
            continue
        t_solved = time.time()
        try:
            tables = store.finalize(parts, units, extra, n)
        except BadPart as exc:  # changed between the check and the merge
            forget(exc.batches)
            store.write_manifest(manifest, lock)
            todo = exc.batches
    manifest["timings"] = {"solve_s": round(t_solved - t_solve, 3),
                           "total_s": round(time.time() - t0, 3)}
    manifest["batches_done"] = list(range(n_batches))
    manifest["status"] = "complete"
    manifest["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    manifest["tables"] = tables
    counts = {"summary": tables[SUMMARY]["rows"]}
    for kind, name in (("histories", "histories.parquet"), ("vehicles", "vehicles.parquet")):
        if name in tables:
            counts[kind] = tables[name]["rows"]
    manifest["rows"] = counts
    outcome = _outcome(out_dir, n, n_batches, skipped, t0, counts, tables[SUMMARY])
    manifest["failed"] = outcome.n_failed
    store.write_manifest(manifest, lock)
    store.remove_parts(manifest)
    return outcome


SOLVE_TRIES = 3  # a batch whose parts are found wrong is solved again, up to this often


def _outcome(out_dir, n, n_batches, skipped, t0, counts, record) -> RunOutcome:
    # (pyarrow, not pandas: a third of the time, at the end of a run); the summary as it
    # was recorded, read once
    summary = parquet_from(read_checked(out_dir / SUMMARY, record), ["case_id", "status"])
    failed = [(c, s) for c, s in zip(summary.column("case_id").to_pylist(),
                                     summary.column("status").to_pylist()) if s != "ok"]
    return RunOutcome(out_dir, n, len(failed),
                      [{"case_id": int(c), "reason": s} for c, s in failed[:50]],
                      time.time() - t0, n_batches, skipped, counts)


# ------------------------------------------------------------------------- dry run

# calibration on truncated runs (docs/commands.md, vpbi run --dry-run): per cost class, a
# group of scenarios (at most a lane group's 32) cut to two lengths; the difference of the
# times is the per-step cost, the rest the per-scenario set-up
CALIBRATION_STEPS = (200, 2000)
CALIBRATION_GROUP = 32
CALIBRATION_BUDGET_S = 6.0  # after this, classes not timed take the timed ones' mean rate


def cost_classes(plan: Plan) -> tuple[np.ndarray, np.ndarray]:
    """(class of each grid point, its steps per grid point) — the grid points whose
    scenarios cost alike per step: the same bridge variant and mode count, vehicle
    structure ([[traffic]]: traffic variant; a vehicle that changes speed, planned point by
    point: its model and preset, and whether it does) and output points."""
    from ..study.points import _distinct_rows

    study, rec = plan.study, plan.points
    var = rec.var
    if study.case.traffic is not None:
        veh = var["traffic"]
    elif study.case.stream is not None:
        veh = var["stream"]
    elif study.pointwise:  # (no vehicle objects in the study: built per point)
        kinds: dict = {}
        for v in np.unique(var["vehicle"]).tolist():
            sec = study.section("vehicle", v)
            kinds[v] = (sec.model, getattr(sec, "preset", None), sec.acceleration != 0.0)
        ids = {k: n for n, k in enumerate(dict.fromkeys(kinds.values()))}
        veh = np.array([ids[kinds[v]] for v in var["vehicle"].tolist()], dtype=np.int64)
    else:
        veh = study.structures()[rec.vehicle]
    # a closed-form simple span costs by its mode count alone (any span: the lanes of one
    # group may hold different spans); other bridges by their variant (FE tables, modes files)
    closed = {b: _closed_form(study.section("bridge", b))
              for b in np.unique(var["bridge"]).tolist()}
    bridge = np.where([closed[b] for b in var["bridge"].tolist()], -1, var["bridge"])
    keys = np.stack([bridge, rec.modes, veh, var["output"]], 1)
    _, inv = _distinct_rows(keys)
    return inv.reshape(-1), rec.n_steps.astype(np.float64)


def _closed_form(b) -> bool:
    return b.model == "simply_supported" and not getattr(b, "damage", None)


def calibrate(plan: Plan, group: int = CALIBRATION_GROUP) -> dict:
    """Seconds of solving this case will take on this machine, from truncated runs: for
    each cost class (cost_classes; the largest share of the work first), a group of
    min(``group``, the run's scenarios) of its scenarios (repeated where it has fewer: a
    batch fills the lanes and threads with other classes' scenarios) solved through the
    batch path (road, set-up, kernels, metrics; no file writing) cut to
    CALIBRATION_STEPS[0] and [1] steps. t = a + b·steps over the group gives b [s per
    scenario-step] and a [s per scenario]; the class then costs b × its steps + a × its
    scenarios. Each class is solved once untimed first (kernels loaded or compiled).
    Classes beyond CALIBRATION_BUDGET_S take the timed classes' mean seconds per step."""
    study, rec = plan.study, plan.points
    cls, steps = cost_classes(plan)
    reps = plan.n_scenarios / max(1, plan.grid.size)  # scenarios per grid point, mean
    n_cls = int(cls.max()) + 1 if cls.size else 0
    work = np.bincount(cls, weights=steps, minlength=n_cls) * reps
    points = np.bincount(cls, minlength=n_cls) * reps
    k1, k2 = CALIBRATION_STEPS
    # steps each grid point spends on the run-up (its first ones): they cost as the group's
    # first steps do, the others as its steps on the deck
    app_steps = np.minimum(np.where(rec.speed > 0, rec.approach / (rec.speed * rec.dt), 0.0),
                           steps)
    t_start = time.perf_counter()
    est = timed_work = timed_s = loading = 0.0
    untimed = []
    sample_scen = 0
    for c in np.argsort(-work, kind="stable").tolist():
        if time.perf_counter() - t_start > CALIBRATION_BUDGET_S:
            untimed.append(c)
            continue
        size = min(group, plan.n_scenarios)
        items = []
        for gg in np.flatnonzero(cls == c)[:size].tolist():
            items += batch_items(study, rec, plan.numbering, _first_case(plan, gg),
                                 _first_case(plan, gg + 1))
        items = [items[j % len(items)] for j in range(size)]
        loading += _warm_up(study, rec, items)
        # t = a·n + b·steps on the deck (two lengths), then the run-up's first k2 steps
        a, b_deck = _rates(study, rec, items, k1, k2, -1)
        s2 = sum(min(k2, int(rec.n_steps[i])) for _, _, i, _ in items)
        t_run = _best_time(study, rec, items, k2)
        b_run = max(t_run - a * len(items), 0.0) / max(s2, 1)
        run_up = float(app_steps[cls == c].sum()) * reps
        class_s = b_run * run_up + b_deck * (work[c] - run_up) + a * points[c]
        est += class_s
        timed_work += work[c]
        timed_s += class_s
        sample_scen += len(items)
    if untimed:
        est += timed_s / max(timed_work, 1.0) * float(work[untimed].sum())
    el = time.perf_counter() - t_start
    return {"classes": n_cls, "classes_timed": n_cls - len(untimed),
            "sample_scenarios": sample_scen, "seconds": el, "loading_s": loading,
            "estimated_solve_s": est + loading,
            "steps_per_second": plan.total_steps / est if est > 0 else float("inf")}


def _first_case(plan: Plan, g: int) -> int:
    """The case_id of grid point g's first realisation (g = the grid size: n_scenarios)."""
    num = plan.numbering
    if g >= plan.grid.size:
        return plan.n_scenarios
    return g * num if isinstance(num, int) else int(num[g])


CACHE_LOAD_S = 0.4  # s a fresh process takes to load a kernel from numba's cache


def _warm_up(study, rec, items) -> float:
    """Seconds the run will spend loading the kernels this group needs (a fresh process
    loads them from numba's cache, as this one did); where this call compiled one, the
    compilation is not the run's (it finds the cache filled): CACHE_LOAD_S instead."""
    from ..core import solver

    compiled = []
    notice = solver.compile_notice

    def heard(what):
        compiled.append(what)
        if notice is not None:
            notice(what)

    solver.compile_notice = heard
    try:
        t = time.perf_counter()
        solve_points(study, rec, items, record_history=False, steps=20)
        took = time.perf_counter() - t
    finally:
        solver.compile_notice = notice
    return CACHE_LOAD_S * len(compiled) if compiled else took


def _rates(study, rec, items, k1: int, k2: int, sign: int) -> tuple[float, float]:
    """(a [s per scenario], b [s per scenario-step]) of the group cut to k1 and k2 steps
    (sign -1: on the deck from the start, run/solve.truncated), t = a·n + b·steps."""
    t1 = _best_time(study, rec, items, sign * k1)
    t2 = _best_time(study, rec, items, sign * k2)
    s1 = sum(min(k1, int(rec.n_steps[i])) for _, _, i, _ in items)
    s2 = sum(min(k2, int(rec.n_steps[i])) for _, _, i, _ in items)
    b = max((t2 - t1) / (s2 - s1), 0.0) if s2 > s1 else t2 / max(s2, 1)
    return max(t2 - b * s2, 0.0) / len(items), b


def _best_time(study, rec, items, steps: int, repeat: int = 1) -> float:
    best = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        solve_points(study, rec, items, record_history=False, steps=steps)
        best = min(best, time.perf_counter() - t)
    return best


def dry_run(plan: Plan, batch_size: int, workers: int, executor: str = "local") -> dict:
    """Grid size, batches and an estimated solve time from ``calibrate``. With several
    workers (or Dask) each runs single-threaded, so the calibration does too and the
    estimate assumes the workers scale linearly (true up to the cores of the machine)."""
    import numba

    parallel = workers > 1 or executor == "dask"
    threads = numba.get_num_threads()
    if parallel:
        numba.set_num_threads(1)
    try:
        cal = calibrate(plan, min(batch_size, CALIBRATION_GROUP))
    finally:
        numba.set_num_threads(threads)
    n = plan.n_scenarios
    batches = math.ceil(n / batch_size)
    est = cal["estimated_solve_s"] / (workers if parallel else 1)
    return {"grid_points": plan.grid.size, "realizations": plan.realizations,
            "realizations_label": plan.realizations_label,
            "scenarios": n, "batch_size": batch_size, "batches": batches,
            "workers": workers, "threads_per_worker": 1 if parallel else threads,
            "scenario_steps": plan.total_steps, "calibration": cal,
            "estimated_solve_s": est,
            "estimated_scenarios_per_s": n / est if est > 0 else float("inf")}
