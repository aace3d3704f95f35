"""Executors: local processes and Dask give the same results; a lost worker loses nothing;
memory is bounded by the batch, not the grid; --dry-run solves nothing."""

import json
import os
import signal
import subprocess
import sys
import textwrap

import pandas as pd
import pytest
from typer.testing import CliRunner

from conftest import Interrupt, interrupt_after

from vpbi_cli.study.schema import load_case
from vpbi_cli.cli import app
from vpbi_cli.run.executor import run_plan
from vpbi_cli.study.grid import build_grid
from vpbi_cli.run.plan import make_plan

runner = CliRunner()

CASE = """
[study]
name = "ex"
[vehicle]
preset = "quarter_truck"
[bridge]
modes = 3
[roughness]
class = "B"
realizations = 2
[solver]
dt = 0.001
[output]
histories = {histories}
[sweep]
speed_kmh = [40.0, 60.0, 80.0]
span = [20.0, 25.0, 30.0]
"""

# slow enough batches (about 0.1-0.2 s each) that a worker can be killed with work in flight
SLOW = """
[study]
name = "slow"
[vehicle]
preset = "quarter_truck"
speed = 2.0
[bridge]
span = 40.0
modes = 3
[solver]
dt = 0.0002
[output]
histories = false
[sweep]
"vehicle.body_mass" = { start = 3000.0, stop = 6000.0, num = 24 }
"""


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def write(tmp_path, text, name="case.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_grid_point_by_index_equals_the_expanded_grid(tmp_path):
    for extra in ("", "combine = \"zip\"\n"):
        text = CASE.format(histories="false")
        if extra:
            text = text.replace("span = [20.0, 25.0, 30.0]", "span = [20.0, 25.0, 30.0]\n" + extra)
        p = write(tmp_path, text)
        grid = build_grid(load_case(p).case, str(p))
        pts = list(grid.points())
        assert [grid.point(i) for i in range(grid.size)] == pts
        with pytest.raises(IndexError):
            grid.point(grid.size)


def test_dask_executor_equals_local_executor(tmp_path):
    pytest.importorskip("distributed")
    p = write(tmp_path, CASE.format(histories="true"))
    a, b = tmp_path / "local", tmp_path / "dask"
    r = invoke("run", p, "--out", a, "-q", "--batch-size", "4")
    assert r.exit_code == 0, r.stdout + r.stderr
    r = invoke("run", p, "--out", b, "-q", "--batch-size", "4", "--executor", "dask",
               "--workers", "2", "--json")
    assert r.exit_code == 0, r.stdout + r.stderr
    assert json.loads(r.stdout)["scenarios"] == 18
    for name in ("summary.parquet", "histories.parquet"):
        pd.testing.assert_frame_equal(pd.read_parquet(a / name), pd.read_parquet(b / name))
    man = json.loads((b / "manifest.json").read_text())
    assert man["executor"] == "dask" and man["batches_done"] == list(range(5))
    assert not (b / "parts").exists()


def test_a_worker_killed_mid_run_loses_and_duplicates_nothing(tmp_path):
    distributed = pytest.importorskip("distributed")
    p = write(tmp_path, SLOW)
    ref = tmp_path / "ref"
    assert invoke("run", p, "--out", ref, "-q", "--batch-size", "2").exit_code == 0
    killed = []

    def kill_one_worker(done, total):
        if not killed:
            client = distributed.default_client()
            pids = client.run(os.getpid)  # worker address -> process id
            victim = sorted(pids.values())[0]
            os.kill(victim, signal.SIGKILL)
            killed.append((victim, done, total))

    out = tmp_path / "dask"
    outcome = run_plan(make_plan(load_case(p)), out, batch_size=2, workers=2,
                       progress=kill_one_worker, executor="dask")
    assert killed and killed[0][1] < killed[0][2]  # killed with batches still to run
    assert outcome.n_scenarios == 24 and outcome.n_failed == 0
    a = pd.read_parquet(ref / "summary.parquet")
    b = pd.read_parquet(out / "summary.parquet")
    assert b["case_id"].is_unique and len(b) == 24
    pd.testing.assert_frame_equal(a, b)


def test_dask_run_resumes_like_a_local_one(tmp_path):
    pytest.importorskip("distributed")
    p = write(tmp_path, SLOW)

    out = tmp_path / "o"
    with pytest.raises(Interrupt):
        run_plan(make_plan(load_case(p)), out, batch_size=2, workers=2,
                 progress=interrupt_after(3), executor="dask")
    man = json.loads((out / "manifest.json").read_text())
    assert man["status"] == "running" and len(man["batches_done"]) == 3
    r = invoke("run", p, "--out", out, "--resume", "--json", "-q", "--batch-size", "2",
               "--executor", "dask", "--workers", "2")
    assert r.exit_code == 0, r.stdout + r.stderr
    # batches finished by the workers after the interruption are found on disk and kept
    assert json.loads(r.stdout)["skipped_batches"] >= 3
    ref = tmp_path / "ref"
    assert invoke("run", p, "--out", ref, "-q", "--batch-size", "2").exit_code == 0
    pd.testing.assert_frame_equal(pd.read_parquet(ref / "summary.parquet"),
                                  pd.read_parquet(out / "summary.parquet"))


def test_bad_executor_options_are_exit_2(tmp_path):
    p = write(tmp_path, CASE.format(histories="false"))
    r = invoke("run", p, "--out", tmp_path / "o", "--executor", "spark")
    assert r.exit_code == 2 and "'spark' is not one of 'local', 'dask'" in r.stderr
    r = invoke("run", p, "--out", tmp_path / "o", "--scheduler", "tcp://127.0.0.1:1")
    assert r.exit_code == 2 and "--scheduler needs --executor dask" in r.stderr
    assert not (tmp_path / "o" / "summary.parquet").exists()


def test_unreachable_scheduler_is_exit_2(tmp_path):
    pytest.importorskip("distributed")
    p = write(tmp_path, CASE.format(histories="false"))
    r = invoke("run", p, "--out", tmp_path / "o", "--executor", "dask", "--scheduler",
               "tcp://127.0.0.1:9")
    assert r.exit_code == 2 and "cannot reach the Dask scheduler" in r.stderr
    assert not (tmp_path / "o").exists()  # nothing written before the cluster is reached


def test_dry_run_reports_and_writes_nothing(tmp_path):
    p = write(tmp_path, CASE.format(histories="true"))
    r = invoke("run", p, "--out", tmp_path / "o", "--dry-run", "--json", "-q",
               "--batch-size", "4")
    assert r.exit_code == 0, r.stdout + r.stderr
    info = json.loads(r.stdout)
    assert info["scenarios"] == 18 and info["batches"] == 5 and info["grid_points"] == 9
    assert info["estimated_solve_s"] > 0 and info["calibration"]["steps_per_second"] > 0
    assert not (tmp_path / "o").exists()
    r = invoke("run", p, "--out", tmp_path / "o", "--dry-run", "-q", "--batch-size", "4")
    assert "estimated solve time" in r.stdout and "batches: 5" in r.stdout


PEAK_RSS = textwrap.dedent("""
    import sys
    from vpbi_cli.study.schema import load_case
    from vpbi_cli.run.executor import run_plan
    from vpbi_cli.run.plan import make_plan
    run_plan(make_plan(load_case(sys.argv[1])), sys.argv[2], batch_size=int(sys.argv[3]))
    # VmHWM: this process's own peak (ru_maxrss carries the parent's peak over fork + exec)
    with open("/proc/self/status") as fh:
        print([ln.split()[1] for ln in fh if ln.startswith("VmHWM")][0])  # KiB
""")


def _peak_rss_kib(tmp_path, n_points, batch, name):
    text = CASE.format(histories="false").replace(
        "speed_kmh = [40.0, 60.0, 80.0]\nspan = [20.0, 25.0, 30.0]",
        f"\"vehicle.body_mass\" = {{ start = 3000.0, stop = 6000.0, num = {n_points} }}")
    text = text.replace("[vehicle]\n", "[vehicle]\nspeed_kmh = 80.0\n")
    p = write(tmp_path, text, f"{name}.toml")
    out = subprocess.run([sys.executable, "-c", PEAK_RSS, str(p), str(tmp_path / name),
                          str(batch)], capture_output=True, text=True, check=True,
                         env={**os.environ, "NUMBA_NUM_THREADS": "1"})
    return int(out.stdout.split()[-1])


def test_memory_is_bounded_by_the_batch_not_the_grid(tmp_path):
    # 20 x more scenarios at the same batch size: peak memory grows by far less than the
    # results would take if they were held (the 100 000-scenario figure: benchmarks/)
    small = _peak_rss_kib(tmp_path, 50, 64, "small")  # 100 scenarios
    big = _peak_rss_kib(tmp_path, 1000, 64, "big")  # 2000 scenarios
    assert big - small < 40 * 1024, (small, big)  # under 40 MiB of growth
    assert big < 1024 * 1024  # and under 1 GiB in all


@pytest.mark.slow
def test_hundred_thousand_scenarios_under_one_gib(tmp_path):
    # the figure (about 2.5 min here); the test above covers the behaviour
    text = CASE.format(histories="false").replace(
        "speed_kmh = [40.0, 60.0, 80.0]\nspan = [20.0, 25.0, 30.0]",
        "speed_kmh = { start = 30.0, stop = 125.0, step = 5.0 }\n"
        "span = { start = 16.0, stop = 34.0, step = 2.0 }\n"
        "Kp = { start = 0.8e10, stop = 1.7e10, num = 10 }\nCp = [1e7, 2e7, 3e7, 4e7, 5e7]")
    text = text.replace("realizations = 2", "realizations = 10")
    p = write(tmp_path, text, "big.toml")
    out = subprocess.run([sys.executable, "-c", PEAK_RSS, str(p), str(tmp_path / "big"),
                          "256"], capture_output=True, text=True, check=True)
    assert int(out.stdout.split()[-1]) < 1024 * 1024
    assert len(pd.read_parquet(tmp_path / "big" / "summary.parquet",
                               columns=["case_id"])) == 100_000


def test_existing_scheduler_by_address(tmp_path):
    distributed = pytest.importorskip("distributed")
    import logging

    p = write(tmp_path, CASE.format(histories="false"))
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None,
                                  silence_logs=logging.ERROR) as cluster:
        r = invoke("run", p, "--out", tmp_path / "o", "-q", "--batch-size", "8",
                   "--executor", "dask", "--scheduler", cluster.scheduler_address)
        assert r.exit_code == 0, r.stdout + r.stderr
    r = invoke("run", p, "--out", tmp_path / "ref", "-q", "--batch-size", "8")
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "ref" / "summary.parquet"),
                                  pd.read_parquet(tmp_path / "o" / "summary.parquet"))


def test_resume_with_another_batch_size_is_refused(tmp_path):
    p = write(tmp_path, CASE.format(histories="false"))

    with pytest.raises(Interrupt):
        run_plan(make_plan(load_case(p)), tmp_path / "o", batch_size=4,
                 progress=interrupt_after(1))
    r = invoke("run", p, "--out", tmp_path / "o", "--resume", "--batch-size", "8")
    assert r.exit_code == 2 and "started with 4" in r.stderr


def test_dask_executor_without_dask_installed_says_how_to_get_it(tmp_path, monkeypatch):
    # a plain `pip install vpbi` has no Dask: the run stops before writing, exit 2
    monkeypatch.setitem(sys.modules, "distributed", None)  # import now raises ImportError
    p = write(tmp_path, CASE.format(histories="false"))
    r = invoke("run", p, "--out", tmp_path / "o", "--executor", "dask", "-q")
    assert r.exit_code == 2 and "pip install 'vpbi[dask]'" in r.stderr
    assert not (tmp_path / "o").exists()  # checked before the results folder is made


def test_progress_moves_within_a_batch(tmp_path):
    # issue 14: one batch of 45 scenarios, the progress callback hears the kernel's parts
    # (two lane groups of 32 lanes: a fraction of the batch each) before the batch is done;
    # the summary equals the one of a run without a progress callback
    from vpbi_cli.core import lanes

    p = write(tmp_path, CASE.format(histories="false").replace("realizations = 2",
                                                              "realizations = 5"))
    assert 9 * 5 > lanes.LANES
    calls = []
    run_plan(make_plan(load_case(p)), tmp_path / "o",
             progress=lambda done, total: calls.append((done, total)))
    assert calls[-1] == (1, 1)
    parts = [d for d, _ in calls[:-1]]
    assert len(parts) >= 2 and all(0 < d < 1 for d in parts) and parts == sorted(parts)
    run_plan(make_plan(load_case(p)), tmp_path / "quiet")
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "o" / "summary.parquet"),
                                  pd.read_parquet(tmp_path / "quiet" / "summary.parquet"))


def test_batches_in_flight_together_give_what_one_at_a_time_gives(tmp_path, monkeypatch):
    # issue 14: one process works on IN_FLIGHT = 2 batches at once (the Python of one while
    # the other's kernels run); batches are independent, so the summary and histories are
    # those of one batch at a time, and the progress callback never goes back
    from vpbi_cli.run import executor

    p = write(tmp_path, CASE.format(histories="true"))
    seen = []
    run_plan(make_plan(load_case(p)), tmp_path / "two", batch_size=2,
             progress=lambda done, total: seen.append(done))
    assert seen == sorted(seen) and seen[-1] == 9
    monkeypatch.setattr(executor, "IN_FLIGHT", 1)
    run_plan(make_plan(load_case(p)), tmp_path / "one", batch_size=2)
    for name in ("summary", "histories"):
        pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "one" / f"{name}.parquet"),
                                      pd.read_parquet(tmp_path / "two" / f"{name}.parquet"))


def test_stop_cancels_the_kernel_tasks_not_started():
    # what the executor sets on an error or Ctrl-C with batches in flight on its threads:
    # map_threads starts no task, on one thread or several, and raises Cancelled (a
    # BaseException, so no scenario is recorded as failed for it)
    import numba

    from vpbi_cli.core import jit

    ran, old = [], numba.get_num_threads()
    jit.STOP.set()
    try:
        for threads in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
            numba.set_num_threads(threads)
            with pytest.raises(jit.Cancelled):
                jit.map_threads(ran.append, list(range(8)))
    finally:
        jit.STOP.clear()
        numba.set_num_threads(old)
    assert ran == [] and not issubclass(jit.Cancelled, Exception)
    jit.map_threads(ran.append, list(range(8)))
    assert sorted(ran) == list(range(8))


def test_no_batch_starts_after_one_in_flight_fails(tmp_path, monkeypatch):
    # batch 1 fails while batch 0 is still being solved: batch 0 is recorded, the error is
    # raised, and no later batch is started (two in flight: 0 and 1 only)
    import time

    from vpbi_cli.run import executor

    started = []

    def fake(task, report=None):
        started.append(task.batch)
        if task.batch == 1:
            raise RuntimeError("batch 1 broke")
        time.sleep(0.5 if task.batch == 0 else 0.0)
        return {"batch": task.batch, "rows": 2, "failed": 0}

    monkeypatch.setattr(executor, "run_batch", fake)
    # (kernels as if compiled: a first run would solve batch 0 alone; the fake writes no
    # parts, which a batch's record reads back: taken as they are said to be)
    monkeypatch.setattr("vpbi_cli.core.solver._uncompiled", lambda kernel: False)
    monkeypatch.setattr(executor.ResultStore, "verify_batch", lambda *a: a[6])
    p = write(tmp_path, CASE.format(histories="false"))
    with pytest.raises(RuntimeError, match="batch 1 broke"):
        run_plan(make_plan(load_case(p)), tmp_path / "o", batch_size=2)
    assert sorted(started) == [0, 1]
    man = json.loads((tmp_path / "o" / "manifest.json").read_text())
    assert man["batches_done"] == [0]


@pytest.mark.parametrize("compiled", [(), ("lane",), ("lane", "general")])
def test_a_batch_starts_once_the_one_before_runs_its_kernels(monkeypatch, compiled):
    # no kernel compiled (a fresh install): batch 0 alone, where Ctrl-C stops its compile;
    # one compiled (a quarter-car user never compiles the general kernel): batch 1 starts
    # as batch 0's kernels report their first part (not before: two batches setting up at
    # once share the GIL), while batch 0 still runs; a batch that never reports (no kernel
    # ran) lets the next start when it ends
    import time
    import types

    from vpbi_cli.core import solver
    from vpbi_cli.run import executor

    spans, reported = {}, {}

    def fake(task, report=None):
        t0 = time.perf_counter()
        time.sleep(0.15)
        if task.batch != 1 and report is not None:  # (batch 0 alone: no progress shown)
            reported[task.batch] = time.perf_counter()
            report(0.5)
        time.sleep(0.15)
        spans[task.batch] = (t0, time.perf_counter())
        return {"batch": task.batch, "rows": 2, "failed": 0}

    names = {solver.KERNELS[0]: "lane", solver.KERNELS[1]: "general"}
    monkeypatch.setattr(executor, "run_batch", fake)
    monkeypatch.setattr(solver, "_uncompiled", lambda kernel, last=None:
                        names[kernel] not in compiled)
    recorded = []
    tasks = [types.SimpleNamespace(batch=b) for b in range(3)]
    executor._overlapped(tasks, lambda meta: recorded.append(meta["batch"]), None, 2)
    assert recorded == [0, 1, 2]
    if compiled:
        assert reported[0] <= spans[1][0] < spans[0][1]
    else:
        assert spans[1][0] >= spans[0][1]
    assert spans[2][0] >= spans[1][1]  # batch 1 never reported: batch 2 waited for its end


def test_one_batch_at_a_time_where_two_would_pass_the_memory_limit(tmp_path, monkeypatch):
    # the batch size is chosen so that one batch fits LIMITS["batch_memory_bytes"]; where two
    # would not, the process keeps one in flight
    from vpbi_cli.run import executor
    from vpbi_cli.run.plan import batch_memory
    from vpbi_cli.study.checks import LIMITS

    plan = make_plan(load_case(write(tmp_path, CASE.format(histories="true"))))
    one = batch_memory(plan, 2)
    monkeypatch.setitem(LIMITS, "batch_memory_bytes", (1.5 * one,) + LIMITS["batch_memory_bytes"][1:])

    def refuse(*args):
        raise AssertionError("two batches in flight over the memory limit")

    monkeypatch.setattr(executor, "_overlapped", refuse)
    run_plan(plan, tmp_path / "o", batch_size=2)
    assert len(pd.read_parquet(tmp_path / "o" / "summary.parquet")) == 18


def test_progress_errors_are_raised_not_blamed_on_scenarios(tmp_path, monkeypatch):
    """A progress callback that raises (stderr closed under a bar) stops the run with its
    own error, as before the batch stopped being split; it is not taken for a scenario's
    error (which would solve the batch again one at a time and mark every row failed).
    And while a batch that raised is solved one scenario at a time, the callback hears it."""
    from vpbi_cli.run import solve as solve_mod

    p = write(tmp_path, CASE.format(histories="false"))

    def broken(done, total):
        if 0 < done < 1:
            raise ValueError("I/O operation on closed file")

    with pytest.raises(ValueError, match="closed file"):
        run_plan(make_plan(load_case(p)), tmp_path / "o", progress=broken)
    real = solve_mod.solve

    def first_batch_call_raises(scen, **kw):
        if len(scen) > 1:
            raise ArithmeticError("a degenerate scenario")
        return real(scen, **kw)

    monkeypatch.setattr(solve_mod, "solve", first_batch_call_raises)
    calls = []
    run_plan(make_plan(load_case(p)), tmp_path / "again",
             progress=lambda done, total: calls.append(done))
    parts = [d for d in calls if 0 < d < 1]
    assert len(parts) >= 2 and parts == sorted(parts)
    assert (pd.read_parquet(tmp_path / "again" / "summary.parquet")["status"] == "ok").all()
