"""Issue 11: results folders vpbi owns, resume integrity, bounded work, strict input, exit
codes. Each test names the failure it guards against."""

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import MINIMAL_CASE, Interrupt, interrupt_after, invoke, write

from vpbi_cli.study.schema import load_case
from vpbi_cli.run.executor import run_plan
from vpbi_cli.run.plan import make_plan
from vpbi_cli.run.store import FolderLock, ResultStore


BASE = (MINIMAL_CASE.replace('name = "mini"', 'name = "safe"')
        + "[output]\nhistories = {histories}\n")
SWEEP = '[sweep]\nspan = { start = 10.0, stop = 28.0, step = 2.0 }\n'  # 10 points


def case_text(histories: str = "false", extra: str = "") -> str:
    return BASE.format(histories=histories) + extra


def no_traceback(r) -> bool:
    out = (r.stdout or "") + (r.stderr or "")
    return "Traceback" not in out and (r.exception is None or isinstance(r.exception,
                                                                         SystemExit))


def tree(folder: Path) -> dict:
    """Every file under a folder with its bytes (to prove nothing changed)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


# ------------------------------------------------------------------ folders vpbi owns

@pytest.mark.parametrize("how", ["name", "set", "stem", "dot"])
def test_study_name_cannot_escape_results(how, tmp_path, monkeypatch):
    # 1. name ".." used to write into (and delete from) the working folder
    monkeypatch.chdir(tmp_path)
    (tmp_path / "parts").mkdir()
    (tmp_path / "parts" / "mine.txt").write_text("keep")
    if how == "name":
        p = write(tmp_path, case_text().replace('name = "safe"', 'name = ".."'))
        args = []
    elif how == "dot":
        p = write(tmp_path, case_text().replace('name = "safe"', 'name = "."'))
        args = []
    elif how == "set":
        p = write(tmp_path, case_text())
        args = ["--set", "study.name=.."]
    else:  # a file called ...toml has the stem '..'
        p = write(tmp_path, case_text().replace('name = "safe"\n', ''), "...toml")
        args = []
    before = tree(tmp_path)
    r = invoke("run", p, "-q", *args)
    if how == "stem":  # the stem is made safe: results/study
        assert r.exit_code == 0, r.stderr
        assert (tmp_path / "results" / "study" / "summary.parquet").exists()
        after = {k: v for k, v in tree(tmp_path).items() if not k.startswith("results")}
        assert after == before
        return
    assert r.exit_code == 2 and "study.name" in r.stderr and "not a usable folder" in r.stderr
    assert tree(tmp_path) == before
    if how == "set":
        assert r.stderr.startswith("error: --set study.name=..")


def test_overwrite_refuses_a_folder_vpbi_did_not_make(tmp_path):
    # 2. --overwrite used to delete parts/ and report/ of any folder with a manifest.json
    p = write(tmp_path, case_text())
    out = tmp_path / "theirs"
    (out / "parts").mkdir(parents=True)
    (out / "parts" / "data.bin").write_bytes(b"x")
    (out / "report").mkdir()
    (out / "report" / "notes.md").write_text("mine")
    (out / "manifest.json").write_text(json.dumps({"tool": "other"}))
    (out / "summary.parquet").write_bytes(b"not ours")
    before = tree(out)
    for extra in ([], ["--overwrite"], ["--resume"]):
        r = invoke("run", p, "--out", out, "-q", *extra)
        assert r.exit_code == 2 and "not made by vpbi" in r.stderr, r.stderr
        assert tree(out) == before


def test_overwrite_removes_only_vpbi_files(tmp_path):
    p = write(tmp_path, case_text("true", SWEEP))
    out = tmp_path / "o"
    assert invoke("run", p, "--out", out, "-q").exit_code == 0
    assert invoke("report", out, "--json").exit_code == 0
    (out / "my_notes.txt").write_text("keep me")
    (out / "report" / "my_plot.png").write_bytes(b"keep me too")
    r = invoke("run", p, "--out", out, "-q", "--overwrite", "--set", "vehicle.speed_kmh=90")
    assert r.exit_code == 0, r.stderr
    assert (out / "my_notes.txt").read_text() == "keep me"
    assert sorted(os.listdir(out / "report")) == ["my_plot.png"]  # the old report is gone
    assert (pd.read_parquet(out / "summary.parquet")["speed"] == 25.0).all()


@pytest.mark.parametrize("target", [".", "", "case.toml", "other"])
def test_out_onto_cwd_a_file_or_a_foreign_folder_is_exit_2(target, tmp_path, monkeypatch):
    # 3. --out . replaced the input case.toml
    monkeypatch.chdir(tmp_path)
    p = write(tmp_path, case_text())
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "x.csv").write_text("1,2\n")
    before = tree(tmp_path)
    r = invoke("run", p, "--out", target, "-q")
    assert r.exit_code == 2, r.stderr
    assert "not made by vpbi" in r.stderr or "not a folder" in r.stderr
    assert tree(tmp_path) == before


def test_empty_existing_folder_is_fine(tmp_path):
    p = write(tmp_path, case_text())
    (tmp_path / "empty").mkdir()
    assert invoke("run", p, "--out", tmp_path / "empty", "-q").exit_code == 0


# ------------------------------------------------------------------ resume integrity

def _plan(p, sets=()):
    return make_plan(load_case(p, list(sets)))


def _run_interrupted(p, out, after, batch_size=2, sets=()):
    with pytest.raises(Interrupt):
        run_plan(_plan(p, sets), out, batch_size=batch_size, progress=interrupt_after(after))


def _reference(tmp_path, p, sets=()):
    ref = tmp_path / "ref"
    run_plan(_plan(p, sets), ref, batch_size=2)
    return pd.read_parquet(ref / "summary.parquet")


def test_missing_part_listed_in_manifest_is_solved_again(tmp_path):
    # 4. a manifest listing batches whose parts are missing gave a 20-of-40-row summary
    p = write(tmp_path, case_text("true", SWEEP))
    ref = _reference(tmp_path, p)
    out = tmp_path / "o"
    _run_interrupted(p, out, 3)
    store = ResultStore(out)
    store.part_path("summary", 1).unlink()
    store.part_path("histories", 0).unlink()
    man = json.loads((out / "manifest.json").read_text())
    assert {0, 1} <= set(man["batches_done"])
    r = invoke("run", p, "--out", out, "-q", "--resume", "--json")
    assert r.exit_code == 0, r.stderr
    pd.testing.assert_frame_equal(pd.read_parquet(out / "summary.parquet"), ref)
    h = pd.read_parquet(out / "histories.parquet")
    assert sorted(h["case_id"].unique()) == list(range(10))


def test_crash_in_final_clean_up_then_resume_is_complete(tmp_path, monkeypatch):
    p = write(tmp_path, case_text("false", SWEEP))
    ref = _reference(tmp_path, p)
    out = tmp_path / "o"
    real = ResultStore.remove_parts

    def boom(self, man=None):
        raise OSError("disk went away")

    monkeypatch.setattr(ResultStore, "remove_parts", boom)
    with pytest.raises(OSError):
        run_plan(_plan(p), out, batch_size=2)
    monkeypatch.setattr(ResultStore, "remove_parts", real)
    r = invoke("run", p, "--out", out, "-q", "--resume", "--json")
    assert r.exit_code == 0 and json.loads(r.stdout)["failed"] == 0
    pd.testing.assert_frame_equal(pd.read_parquet(out / "summary.parquet"), ref)
    assert not (out / "parts").exists()


def test_crash_inside_the_merge_then_resume_is_complete(tmp_path, monkeypatch):
    p = write(tmp_path, case_text("false", SWEEP))
    ref = _reference(tmp_path, p)
    out = tmp_path / "o"
    calls = []
    real = ResultStore._merge

    def flaky(self, files, target, units, expect):
        calls.append(1)
        raise MemoryError("merge died")

    monkeypatch.setattr(ResultStore, "_merge", flaky)
    with pytest.raises(MemoryError):
        run_plan(_plan(p), out, batch_size=2)
    monkeypatch.setattr(ResultStore, "_merge", real)
    assert not (out / "summary.parquet").exists()
    r = invoke("run", p, "--out", out, "-q", "--resume")
    assert r.exit_code == 0
    pd.testing.assert_frame_equal(pd.read_parquet(out / "summary.parquet"), ref)


def test_the_merge_takes_the_parts_this_process_wrote_from_memory(tmp_path, monkeypatch):
    # run/store keeps the summary parts it wrote for the merge: the summary is the same
    # file, byte for byte, as one merged from the parts read back from disk (nothing kept)
    import pyarrow.parquet as pq

    from vpbi_cli.run import store as store_mod

    p = write(tmp_path, case_text("false", SWEEP))
    read = []
    real = store_mod.parquet_from
    monkeypatch.setattr(store_mod, "parquet_from",
                        lambda data, columns=None: read.append(columns) or real(data, columns))
    run_plan(_plan(p), tmp_path / "kept", batch_size=2)
    merged_reads = [c for c in read if c is None]  # the merge reads whole parts
    assert merged_reads == []
    monkeypatch.setattr(store_mod, "KEPT_PART_BYTES", 0)
    read.clear()
    run_plan(_plan(p), tmp_path / "disk", batch_size=2)
    assert len([c for c in read if c is None]) == 5
    a, b = (tmp_path / k / "summary.parquet" for k in ("kept", "disk"))
    assert pq.read_table(a).equals(pq.read_table(b), check_metadata=True)
    assert a.read_bytes() == b.read_bytes()


def test_a_part_found_wrong_as_its_batch_is_recorded_is_solved_again(tmp_path, monkeypatch):
    # a batch's parts are read back as it is recorded: a summary part truncated after it
    # was written is removed, the batch is not listed as done, and it is solved again;
    # the summary equals a clean run's
    from vpbi_cli.run import executor

    p = write(tmp_path, case_text("false", SWEEP))
    ref = _reference(tmp_path, p)
    real, runs = executor.run_batch, []

    def spoil_batch_1_once(task, on_solved=None):
        meta = real(task, on_solved)
        runs.append(task.batch)
        if task.batch == 1 and runs.count(1) == 1:
            part = ResultStore(Path(task.out_dir)).part_path("summary", 1)
            part.write_bytes(part.read_bytes()[:100])
        return meta

    monkeypatch.setattr(executor, "run_batch", spoil_batch_1_once)
    out = tmp_path / "o"
    run_plan(_plan(p), out, batch_size=2)
    assert runs.count(1) == 2 and sorted(set(runs)) == [0, 1, 2, 3, 4]
    pd.testing.assert_frame_equal(pd.read_parquet(out / "summary.parquet"), ref)
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"


def test_a_kept_part_is_used_only_while_its_file_is_the_one_written(tmp_path):
    # a part rewritten after it was kept (by another process, a rerun, a hand: same size
    # or not) is read from disk; a kept part is used once
    import pyarrow as pa

    from vpbi_cli.run import store as store_mod

    path = tmp_path / "part-000000.parquet"
    t1 = pa.table({"case_id": [0, 1], "x": [1.0, 2.0]})
    t2 = pa.table({"case_id": [0, 1], "x": [3.0, 4.0]})  # the same size on disk
    store_mod.atomic_write_table(path, t1)
    store_mod._remember_part(path, t1)
    assert store_mod._kept_part(path) is t1
    assert store_mod._kept_part(path) is None  # taken
    store_mod._remember_part(path, t1)
    time.sleep(0.01)
    store_mod.atomic_write_table(path, t2)
    assert store_mod._kept_part(path) is None
    store_mod._remember_part(path, t2)
    path.unlink()
    assert store_mod._kept_part(path) is None


def test_part_copied_over_another_or_truncated_is_solved_again(tmp_path):
    # 7. a part copied over another batch's part merged with duplicated and missing ids
    p = write(tmp_path, case_text("false", SWEEP))
    ref = _reference(tmp_path, p)
    out = tmp_path / "o"
    _run_interrupted(p, out, 4)
    store = ResultStore(out)
    store.part_path("summary", 2).write_bytes(store.part_path("summary", 0).read_bytes())
    data = store.part_path("summary", 1).read_bytes()
    store.part_path("summary", 1).write_bytes(data[:len(data) // 2])
    leftover = store.parts / "summary" / ".part-000003.parquet.abcd1234.tmp"
    leftover.write_bytes(b"half")
    assert invoke("run", p, "--out", out, "-q", "--resume").exit_code == 0
    s = pd.read_parquet(out / "summary.parquet")
    assert s["case_id"].tolist() == list(range(10))
    pd.testing.assert_frame_equal(s, ref)
    assert not leftover.exists()


def test_resuming_a_complete_folder_changes_nothing(tmp_path):
    p = write(tmp_path, case_text("false", SWEEP))
    out = tmp_path / "o"
    assert invoke("run", p, "--out", out, "-q").exit_code == 0
    before = tree(out)
    r = invoke("run", p, "--out", out, "--resume", "--json", "-q")
    assert r.exit_code == 0
    assert json.loads(r.stdout)["scenarios"] == 10
    assert tree(out) == before


def test_truncated_manifest_on_resume_is_exit_2(tmp_path):
    p = write(tmp_path, case_text("false", SWEEP))
    out = tmp_path / "o"
    _run_interrupted(p, out, 2)
    text = (out / "manifest.json").read_text()
    (out / "manifest.json").write_text(text[:len(text) // 2])
    r = invoke("run", p, "--out", out, "--resume")
    assert r.exit_code == 2 and no_traceback(r) and "manifest.json" in r.stderr


def test_resume_with_changed_profile_content_is_refused(tmp_path):
    # 7. 10 rows from the old road and 30 from the new were merged
    x = np.linspace(-5, 40, 200)
    (tmp_path / "road.csv").write_text("x,r\n" + "\n".join(
        f"{a},{0.002 * np.sin(a)}" for a in x))
    p = write(tmp_path, case_text("false", SWEEP + "")
              + '[roughness]\nprofile_file = "road.csv"\n')
    out = tmp_path / "o"
    _run_interrupted(p, out, 2)
    (tmp_path / "road.csv").write_text("x,r\n" + "\n".join(
        f"{a},{0.003 * np.sin(a)}" for a in x))
    r = invoke("run", p, "--out", out, "--resume")
    assert r.exit_code == 2 and "road.csv has changed" in r.stderr


def test_resume_takes_the_batch_size_from_the_manifest(tmp_path):
    p = write(tmp_path, case_text("false", SWEEP))
    out = tmp_path / "o"
    _run_interrupted(p, out, 1, batch_size=3)
    # batch 0 and any other batch that was in flight and finished (run/executor: two at
    # once) are kept and skipped
    kept = len(list((out / "parts" / "summary").glob("part-*.parquet")))
    r = invoke("run", p, "--out", out, "--resume", "--json", "-q")
    assert r.exit_code == 0, r.stderr
    assert json.loads((out / "manifest.json").read_text())["batch_size"] == 3
    assert kept >= 1 and json.loads(r.stdout)["skipped_batches"] == kept


# ------------------------------------------------------------------ the folder lock

def test_a_second_run_on_a_locked_folder_is_exit_2_with_the_pid(tmp_path):
    # 5. two runs into one folder: one died with a traceback, the other kept a partial summary
    p = write(tmp_path, case_text())
    out = tmp_path / "o"
    out.mkdir()
    with FolderLock(out):
        r = invoke("run", p, "--out", out, "-q", "--overwrite")
        assert r.exit_code == 2 and f"pid {os.getpid()}" in r.stderr
        assert "in use by another vpbi run" in r.stderr
    assert not (out / "manifest.json").exists()
    # a lock whose holder died (content left, no flock held) is stale: taken over
    (out / ".vpbi.lock").write_text("pid 999999 on elsewhere since then")
    assert invoke("run", p, "--out", out, "-q").exit_code == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["stale_lock_taken_over"].startswith("pid 999999")


def test_two_concurrent_overwrite_runs_never_leave_a_partial_summary(tmp_path):
    p = write(tmp_path, case_text("true", '[sweep]\nspan = { start = 10.0, stop = 48.0, '
                                          'step = 2.0 }\n'))  # 20 points
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "vpbi_cli.cli", "run", str(p), "--out", str(out),
           "--overwrite", "-q", "--batch-size", "2"]
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                              text=True) for _ in range(2)]
    results = [(pr.wait(timeout=300), pr.stderr.read()) for pr in procs]
    codes = sorted(rc for rc, _ in results)
    assert codes in ([0, 0], [0, 2]), results
    for rc, err in results:
        assert "Traceback" not in err
        if rc == 2:
            assert "in use by another vpbi run (pid" in err
    s = pd.read_parquet(out / "summary.parquet")
    assert s["case_id"].tolist() == list(range(20))
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"


# ------------------------------------------------------------------ roads and batches

def test_roads_do_not_depend_on_the_batch_size(tmp_path):
    # 6. a longer scenario first in the batch used to regenerate a longer road period
    p = write(tmp_path, case_text("true", '[sweep]\nspan = [10.0, 40.0, 25.0, 10.0, 15.0]\n'
                                          '[roughness]\nclass = "C"\nn_min = 0.5\n'
                                          'realizations = 2\n'))
    frames = []
    for bs in (1, 2, 7):
        out = tmp_path / f"bs{bs}"
        r = invoke("run", p, "--out", out, "-q", "--batch-size", bs)
        assert r.exit_code == 0, r.stderr
        frames.append((pd.read_parquet(out / "summary.parquet"),
                       pd.read_parquet(out / "histories.parquet")))
    for s, h in frames[1:]:
        pd.testing.assert_frame_equal(s, frames[0][0], check_exact=True)
        pd.testing.assert_frame_equal(h, frames[0][1], check_exact=True)
    s = frames[0][0]
    # span 10 m appears twice in the grid: the same road gives the same numbers
    a, b = s[(s.span == 10.0) & (s.realization == 0)]["max_tire_force"].tolist()
    assert a == b


# ------------------------------------------------------------------ exit codes

CRASHERS = [
    ("inf span", "", ["--set", "bridge.span=inf"], "finite number"),
    ("inf speed", "", ["--set", "vehicle.speed_kmh=inf"], "finite number"),
    ("nan approach", "", ["--set", "solver.approach_length=nan"], "length in metres"),
    ("study = 5", None, [], "must be a table"),
    ("profile = .", '[roughness]\nprofile_file = "."\n', [], "is a folder"),
    ("5000 digits", "", ["--set", "vehicle.speed_kmh=" + "9" * 5000], "valid number"),
    ("deep arrays", "\n[sweep]\nspan = " + "[" * 3000 + "]" * 3000 + "\n", [],
     "nested too deeply"),
    ("bad scheduler", "", ["--executor", "dask", "--scheduler", "foo://bar"],
     "cannot reach the Dask scheduler"),
    ("bool speed", "", ["--set", "vehicle.speed_kmh=true"], "valid number"),
    ("bool modes", "", ["--set", "bridge.modes=true"], "whole number of modes"),
    ("string bool", "", ["--set", 'output.histories="off"'], "valid boolean"),
    ("spam key", "", ["--set", "bridge.spam=1"], "--set bridge.spam=1: bridge.spam: unknown"),
    ("traffic star", '[sweep]\n"traffic[*].speed_kmh" = [40, 120]\n', [], "matches nothing"),
    ("axles star", '[sweep]\n"vehicle.axles[*].mass" = [400, 500]\n', [], "matches nothing"),
    ("huge index", '[sweep]\n"vehicle.axles[999999999].mass" = [1, 2]\n', [], "out of range"),
    ("10000 spans", "", ["--set", "bridge.spans=[" + ",".join(["10"] * 10000) + "]"],
     "at most 100"),
    ("free vibration", "", ["--set", "solver.free_vibration=1e9"], "less than or equal"),
    ("n_min", '[roughness]\nclass = "B"\nn_min = 1e-6\n', [], "samples per road period"),
    ("1e9 points", '[sweep]\nspan = { start = 10, stop = 1e4, num = 1000 }\n'
                   'speed_kmh = { start = 10, stop = 100, num = 1000 }\n'
                   '"bridge.mass_per_length" = { start = 1e4, stop = 2e4, num = 1000 }\n',
     [], "allowed without --force"),
    ("dt 1e-9 on 200 m", "", ["--set", "solver.dt=1e-9", "--set", "bridge.span=200"],
     "time steps in one scenario"),
    ("histories too big", '[sweep]\n"bridge.mass_per_length" = { start = 1e4, stop = 2e4, '
                          'num = 20 }\n',
     ["--set", "solver.dt=1e-5", "--set", "output.histories=true",
      "--set", "solver.free_vibration=150"], "GiB of bytes of histories on disk"),
]


@pytest.mark.parametrize("name,extra,args,expect", CRASHERS, ids=[c[0] for c in CRASHERS])
def test_bad_input_is_exit_2_never_a_traceback(name, extra, args, expect, tmp_path):
    # 9, 11, 12: these ended in tracebacks, ran unbounded or were coerced
    if extra is None:
        text = "study = 5\n" + case_text().replace('[study]\nname = "safe"\n', "")
    else:
        text = case_text() + extra
    p = write(tmp_path, text)
    out = tmp_path / "o"
    r = invoke("run", p, "--out", out, *args)
    assert r.exit_code == 2, (r.exit_code, r.stderr, r.exception)
    assert no_traceback(r)
    if expect:
        assert expect in r.stderr, r.stderr
    assert not out.exists() or not any(out.iterdir())


def test_limits_are_checked_by_validate_and_dry_run_too(tmp_path):
    p = write(tmp_path, case_text())
    r = invoke("validate", p, "--set", "solver.dt=1e-9", "--set", "bridge.span=200")
    assert r.exit_code == 2 and "time steps in one scenario" in r.stderr
    r = invoke("validate", p, "--json")
    info = json.loads(r.stdout)
    assert info["estimated_history_bytes"] == 0  # histories off
    no_run_up = case_text("true").replace("[solver]\n", "[solver]\napproach_length = 0.0\n")
    p2 = write(tmp_path, no_run_up, "h.toml")
    info = json.loads(invoke("validate", p2, "--json").stdout)
    # no run-up, 20 m + 0.2 m patch at 20 m/s, dt = 1 ms: 1010 steps + the first row,
    # 13 columns (case_id, t, x; 4 at mid-span; 2 of the body; 4 of the axle)
    assert info["history_rows"] == 1011
    assert info["estimated_history_bytes"] == 1011 * 13 * 8
    r = invoke("run", p2, "--dry-run", "--json", "--out", tmp_path / "d")
    assert r.exit_code == 0 and json.loads(r.stdout)["estimated_history_bytes"] == 1011 * 104
    # --force lets a user who means it past a limit (validate only: nothing runs)
    r = invoke("validate", p, "--set", "solver.dt=2e-7", "--set", "bridge.span=200", "--force")
    assert r.exit_code == 0, r.stderr


def test_batch_memory_limit_names_batch_size(tmp_path):
    p = write(tmp_path, case_text("true", '[sweep]\nspan = [200.0, 190.0]\n'))
    r = invoke("run", p, "--out", tmp_path / "o", "--set", "solver.dt=1e-5",
               "--set", "solver.free_vibration=100", "--batch-size", "2")
    assert r.exit_code == 2 and "--batch-size" in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("special", ["/dev/zero", "fifo", "folder"])
def test_case_file_that_is_not_a_regular_file_is_exit_2(special, tmp_path):
    if special == "fifo":
        path = tmp_path / "case.toml"
        os.mkfifo(path)  # opening it would block forever
    elif special == "folder":
        path = tmp_path
    else:
        path = Path(special)
    r = invoke("validate", path)
    assert r.exit_code == 2 and no_traceback(r)


def test_other_commands_bad_input_is_exit_2(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = invoke("init", "nodir/case")
    assert r.exit_code == 2 and "does not exist" in r.stderr and not (tmp_path / "nodir").exists()
    r = invoke("pavement", "--thickness", "1e300", "--elastic-modulus", "1e9")
    assert r.exit_code == 2 and "thickness" in r.stderr and no_traceback(r)
    r = invoke("pavement", "--thickness", "0.1", "--elastic-modulus", "1e300")
    assert r.exit_code == 2 and no_traceback(r)
    write(tmp_path, "x", "afile")
    r = invoke("run", write(tmp_path, case_text()), "--out", "afile/sub")
    assert r.exit_code == 2 and no_traceback(r)


def test_internal_error_is_exit_3_with_a_log(tmp_path, monkeypatch):
    import vpbi_cli.run.plan as runner_mod

    def broken(*a, **k):
        raise RuntimeError("kernel exploded")

    monkeypatch.setattr(runner_mod, "make_plan", broken)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # the log: not in the machine's
    r = invoke("run", write(tmp_path, case_text()), "--out", tmp_path / "o", "--json")
    assert r.exit_code == 3 and no_traceback(r)
    err = json.loads(r.stdout)
    assert err["exit_code"] == 3 and "kernel exploded" in err["message"]
    assert "RuntimeError" in Path(err["log"]).read_text()
    assert len(r.stderr.strip().splitlines()) == 1 and "not in your input" in r.stderr


def test_json_error_object_on_exit_2(tmp_path):
    r = invoke("run", write(tmp_path, case_text()), "--json", "--set", "bridge.span=-1")
    assert r.exit_code == 2
    err = json.loads(r.stdout)
    assert err["exit_code"] == 2 and "bridge.span" in err["messages"][0]


# ------------------------------------------------------------------ degenerate points

def test_degenerate_grid_points_fail_alone(tmp_path):
    # 10, 12: Kp = 1e-300 aborted the run; EI = 1e-308 put inf in an "ok" row
    p = write(tmp_path, case_text("true", '[sweep]\nKp = [1e-300, 1.27e10]\n'))
    r = invoke("run", p, "--out", tmp_path / "a", "--json", "-q")
    assert r.exit_code == 1, r.stderr
    s = pd.read_parquet(tmp_path / "a" / "summary.parquet")
    assert s.loc[0, "status"].startswith("failed:") and s.loc[1, "status"] == "ok"
    p = write(tmp_path, case_text("false", '[sweep]\n"bridge.flexural_rigidity" = '
                                           '[1e-308, 4.87e10]\n'), "ei.toml")
    r = invoke("run", p, "--out", tmp_path / "b", "--json", "-q")
    assert r.exit_code == 1
    s = pd.read_parquet(tmp_path / "b" / "summary.parquet")
    assert s.loc[0, "status"].startswith("failed: non-finite")
    ok = s[s.status == "ok"].select_dtypes("number")
    assert np.isfinite(ok.fillna(0).to_numpy()).all()


def test_implausible_physics_warns_with_the_key(tmp_path):
    p = write(tmp_path, case_text().replace("speed_kmh = 72.0", "speed = 1000.0"))
    r = invoke("run", p, "--out", tmp_path / "o", "--json")
    assert "vehicle.speed: 3600 km/h is above 200 km/h" in r.stderr
    assert "daf below 0.5" in r.stderr  # the vehicle is gone before the deck responds
    # a DMA file in MPa read as Pa
    f = np.logspace(-1, 2, 12)
    E = 200 + 19000 / (1 + np.exp(-1.2 - 0.9 * np.log10(f)))  # MPa
    (tmp_path / "mpa.csv").write_text("f,E\n" + "\n".join(f"{a},{b}" for a, b in zip(f, E)))
    text = case_text() + ('[[pavement.material.layers]]\nthickness = 0.1\n'
                          'dma_file = "mpa.csv"\n')
    r = invoke("validate", write(tmp_path, text, "dma.toml"))
    assert r.exit_code == 0 and 'set dma_unit = "MPa"' in r.stderr


# ------------------------------------------------------------------ the command line

def test_help_keeps_square_brackets_and_lists_choices():
    def text(*args):
        return " ".join(invoke(*args).stdout.split())

    run_help = text("run", "--help")
    assert "pip install 'vpbi[dask]'" in run_help and "--executor <local|dask>" in run_help
    assert "--install-completion" in text("--help")
    assert "[pavement.material]" in text("pavement", "--help")
    assert "--format <md|html>" in text("report", "--help")
    r = invoke("report", ".", "--format", "pdf")
    assert r.exit_code == 2 and "'pdf' is not one of" in r.stderr


def test_set_on_a_swept_key_replaces_the_axis(tmp_path):
    p = write(tmp_path, case_text("false", SWEEP))
    r = invoke("run", p, "--out", tmp_path / "o", "--set", "bridge.span=30", "--json")
    assert r.exit_code == 0
    assert "--set bridge.span=30 replaces the axis sweep.span" in r.stderr
    s = pd.read_parquet(tmp_path / "o" / "summary.parquet")
    assert len(s) == 1 and s["span"].iloc[0] == 30.0
    p = write(tmp_path, case_text("false", "[sweep]\ncontact_patch = [[0.1, 0.1], [0.2, 0.2]]\n"),
              "cp.toml")
    r = invoke("validate", p, "--set", "pavement.contact_length=0.3")
    assert r.exit_code == 2 and "sweep.contact_patch" in r.stderr


def test_ctrl_c_says_how_to_resume(tmp_path, monkeypatch):
    import vpbi_cli.cli as cli

    def interrupt(done, total):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_run_progress", lambda quiet, scenarios: interrupt)
    p = write(tmp_path, case_text("false", SWEEP))
    out = tmp_path / "o"
    r = invoke("run", p, "--out", out, "--batch-size", "3")
    assert r.exit_code == 130
    # none (the callback hears the first batch part way: a batch of 3 runs in the general
    # kernel, which reports as its parts finish), batch 0, or batch 1 too if it finished
    # in flight (run/executor: two at once): the message counts the batches on disk
    kept = len(list((out / "parts" / "summary").glob("part-*.parquet")))
    assert kept in (0, 1, 2)
    assert f"{kept} of 4 batches are saved" in r.stderr and "--resume" in r.stderr
    monkeypatch.undo()
    assert invoke("run", p, "--out", out, "--resume", "-q").exit_code == 0


def test_workers_are_capped_by_the_batches(tmp_path, monkeypatch):
    import vpbi_cli.run.executor as ex

    seen = []
    real = ex._local
    monkeypatch.setattr(ex, "_local", lambda tasks, workers, record, *rest: (
        seen.append(workers), real(tasks, 1, record, *rest))[1])
    p = write(tmp_path, case_text("false", SWEEP))
    assert invoke("run", p, "--out", tmp_path / "o", "--workers", "16",
                  "--batch-size", "4", "-q").exit_code == 0
    assert seen == [3]


def test_fifo_profile_does_not_hang(tmp_path):
    os.mkfifo(tmp_path / "road.csv")
    p = write(tmp_path, case_text() + '[roughness]\nprofile_file = "road.csv"\n')
    t = time.time()
    r = invoke("validate", p)
    assert r.exit_code == 2 and "not a regular file" in r.stderr and time.time() - t < 30


# ------------------------------------------------------------------ found by a fuzz run

MORE_BAD = [
    ("axle on a missing body", '',
     "body that does not exist"),
    ("tiny continuous span", '', "at least 0.1 m"),
    ("huge pulse", '[[pavement.material.layers]]\nthickness = 0.04\nelastic_modulus = 1.4e9\n'
                   '[pavement.material]\npulse_duration = 1e6\n', "pulse_duration"),
    ("huge tyre stiffness", '', "tire_stiffness"),
    ("vehicle beside traffic", '[[traffic]]\nspeed_kmh = 60.0\n', "exclude each other"),
    ("span and spans", '', "not both"),
    ("preset with model", '', "remove model"),
    ("Kp on rigid", '[pavement]\nmodel = "rigid"\n[sweep]\nKp = [1e9, 1e10]\n', "no effect"),
    ("span on spans", '[sweep]\nspan = [20.0, 30.0]\n', "sweep \\\"bridge.spans\\\""),
]
MORE_SETS = {
    "axle on a missing body": ["--set", "vehicle.preset=hs20", "--set",
                               "vehicle.axles=[{body = 7}]"],
    "tiny continuous span": ["--set", "bridge.spans=[20.0, 0.001]"],
    "huge tyre stiffness": ["--set", "vehicle.tire_stiffness=1e300"],
    "span and spans": ["--set", "bridge.spans=[20.0, 20.0]"],
    "preset with model": ["--set", "vehicle.preset=hs20", "--set", "vehicle.model=moving_force"],
    "span on spans": ["--set", "bridge.spans=[20.0, 20.0]"],
}


@pytest.mark.parametrize("name,extra,expect", MORE_BAD, ids=[c[0] for c in MORE_BAD])
def test_more_bad_inputs_are_exit_2(name, extra, expect, tmp_path):
    text = case_text() + extra
    if name in ("span on spans", "tiny continuous span"):
        text = text.replace("span = 20.0\n", "")
    p = write(tmp_path, text)
    r = invoke("validate", p, *MORE_SETS.get(name, []))
    assert r.exit_code == 2, (r.exit_code, r.stderr)
    assert no_traceback(r) and expect.replace("\\", "") in r.stderr, r.stderr


def test_resolved_cases_of_the_new_rules_rerun(tmp_path):
    """case.toml leaves out the keys the stricter rules refuse (vehicle beside traffic, K_p on
    a rigid pavement, span beside spans, model beside a preset, gap of a single vehicle)."""
    text = ('[study]\nname = "rr"\n[[traffic]]\npreset = "hs20"\nspeed_kmh = 60.0\n'
            '[pavement]\nmodel = "rigid"\n[bridge]\nspans = [15.0, 15.0]\nmodes = 4\n'
            '[solver]\ndt = 0.002\n[output]\nhistories = false\n')
    p = write(tmp_path, text)
    assert invoke("run", p, "--out", tmp_path / "a", "-q").exit_code == 0
    r = invoke("validate", tmp_path / "a" / "case.toml")
    assert r.exit_code == 0, r.stderr


def test_set_cannot_index_a_list(tmp_path):
    r = invoke("validate", write(tmp_path, case_text()), "--set",
               "pavement.material.layers[0].thickness=0.1")
    assert r.exit_code == 2 and "does not index lists" in r.stderr


def test_report_on_corrupt_results_is_exit_2(tmp_path):
    p = write(tmp_path, case_text("false", SWEEP))
    out = tmp_path / "o"
    assert invoke("run", p, "--out", out, "-q").exit_code == 0
    man = (out / "manifest.json").read_text()
    (out / "manifest.json").write_text("{")
    r = invoke("report", out, "--no-histories")
    assert r.exit_code == 2 and "manifest.json" in r.stderr
    (out / "manifest.json").write_text(man)
    good = (out / "summary.parquet").read_bytes()
    (out / "summary.parquet").write_bytes(good[:500])
    r = invoke("report", out, "--no-histories")
    assert r.exit_code == 2 and "summary.parquet: 500 bytes" in r.stderr
    r = invoke("report", out, "--no-histories", "--force")  # not Parquet even so: exit 2
    assert r.exit_code == 2 and "not a readable Parquet file" in r.stderr
    pd.DataFrame({"a": [1, 2]}).to_parquet(out / "summary.parquet")
    r = invoke("report", out, "--no-histories", "--force")
    assert r.exit_code == 2 and "not a vpbi summary" in r.stderr
    (out / "summary.parquet").write_bytes(good)
    (tmp_path / "afile").write_text("x")
    r = invoke("report", out, "--no-histories", "--out", tmp_path / "afile" / "x")
    assert r.exit_code == 2 and no_traceback(r)


def test_pavement_writes_only_into_its_own_folders(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    user = tmp_path / "userdir"
    user.mkdir()
    (user / "pavement.json").write_text('{"mine": 1}')
    (user / "decay.png").write_text("precious")
    before = tree(user)
    args = ["pavement", "--elastic-modulus", "1e9", "--thickness", "0.1"]
    for extra in ([], ["--overwrite"]):
        r = invoke(*args, "--out", user, *extra)
        assert r.exit_code == 2 and "holds no vpbi pavement results" in r.stderr
    assert tree(user) == before
    (tmp_path / "afile").write_text("x")
    r = invoke(*args, "--out", tmp_path / "afile" / "x")
    assert r.exit_code == 2 and no_traceback(r)
    assert invoke(*args, "--out", "mine").exit_code == 0
    assert invoke(*args, "--out", "mine", "--overwrite").exit_code == 0  # its own folder


def test_init_needs_a_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = invoke("init", "")
    assert r.exit_code == 2 and not list(tmp_path.iterdir())


# ------------------------------------------------------------------ validate --convergence

def test_convergence_check_reports_the_change_against_a_refined_run(tmp_path):
    """Issue 12, item 3: corners solved at the case's settings and at dt/4, 2x modes; the
    reported change equals the one from two explicit runs; exit 1 beyond the tolerance."""
    p = write(tmp_path, case_text("false", '[sweep]\nspan = [15.0, 20.0, 25.0]\n')
              .replace("dt = 0.001", "dt = 0.002").replace("modes = 4", "modes = 2"))
    r = invoke("validate", p, "--convergence", "--json", "-q")
    assert r.exit_code == 1, r.stderr
    rep = json.loads(r.stdout)
    assert [pt["grid_point"] for pt in rep["points"]] == [0, 2]
    assert not rep["converged"] and rep["points"][0]["beyond_tolerance"]
    coarse = tmp_path / "c"
    fine = tmp_path / "f"
    assert invoke("run", p, "--out", coarse, "-q", "--set", "sweep.span=[15.0]").exit_code == 0
    assert invoke("run", p, "--out", fine, "-q", "--set", "sweep.span=[15.0]", "--set",
                  "solver.dt=0.0005", "--set", "bridge.modes=4").exit_code == 0
    a = pd.read_parquet(coarse / "summary.parquet")["max_midspan_displacement"][0]
    b = pd.read_parquet(fine / "summary.parquet")["max_midspan_displacement"][0]
    got = rep["points"][0]["changes"]["max_midspan_displacement"]
    assert got == pytest.approx(abs(a - b) / abs(b), rel=1e-9)
    # a loose tolerance passes: exit 0, and the text form says so
    r = invoke("validate", p, "--convergence", "--tolerance", "0.9", "-q")
    assert r.exit_code == 0 and "converged" in r.stdout


# ------------------------------------------------------------------ found by a review

def test_a_symlinked_lock_file_is_never_written_through(tmp_path):
    precious = tmp_path / "precious.txt"
    precious.write_text("keep")
    out = tmp_path / "o"
    out.mkdir()
    (out / ".vpbi.lock").symlink_to(precious)
    r = invoke("run", write(tmp_path, case_text()), "--out", out, "-q")
    assert r.exit_code == 2 and "symbolic link" in r.stderr
    assert precious.read_text() == "keep"


def test_an_interrupted_overwrite_leaves_a_folder_vpbi_still_owns(tmp_path, monkeypatch):
    p = write(tmp_path, case_text("false", SWEEP))
    out = tmp_path / "o"
    assert invoke("run", p, "--out", out, "-q").exit_code == 0

    def cut(folder):
        raise KeyboardInterrupt

    monkeypatch.setattr("vpbi_cli.run.store.clear_report", cut)
    with pytest.raises(KeyboardInterrupt):
        run_plan(_plan(p), out, overwrite=True, batch_size=2)
    monkeypatch.undo()
    assert (out / "manifest.json").exists()  # removed last: the folder is still vpbi's
    assert invoke("run", p, "--out", out, "-q", "--overwrite").exit_code == 0


def test_parts_of_another_case_are_not_taken_as_done(tmp_path):
    p = write(tmp_path, case_text("false", SWEEP))
    out = tmp_path / "o"
    _run_interrupted(p, out, 3)
    foreign = tmp_path / "other"
    _run_interrupted(p, foreign, 3, sets=["vehicle.speed_kmh=90"])
    for b in range(3):  # a stale part of another case with the right case_ids
        ResultStore(out).part_path("summary", b).write_bytes(
            ResultStore(foreign).part_path("summary", b).read_bytes())
    assert invoke("run", p, "--out", out, "-q", "--resume").exit_code == 0
    s = pd.read_parquet(out / "summary.parquet")
    assert (s["speed"] == 20.0).all()  # 72 km/h everywhere: the stale parts were re-solved


def test_a_data_file_edited_mid_run_stops_the_run(tmp_path, monkeypatch):
    import vpbi_cli.run.executor as ex

    x = np.linspace(-5, 40, 200)
    road = tmp_path / "road.csv"
    road.write_text("x,r\n" + "\n".join(f"{a},{0.002 * np.sin(a)}" for a in x))
    p = write(tmp_path, case_text("false", SWEEP) + '[roughness]\nprofile_file = "road.csv"\n')
    real = ex.run_batch
    calls = []

    def edit_after_first(task, *rest):
        calls.append(task.batch)
        if len(calls) == 2:
            road.write_text(road.read_text() + "\n41,0.001")
        return real(task, *rest)

    monkeypatch.setattr(ex, "run_batch", edit_after_first)
    r = invoke("run", p, "--out", tmp_path / "o", "--batch-size", "2")
    assert r.exit_code == 2 and "changed while the run was using it" in r.stderr


def test_a_fault_in_vpbi_is_exit_3_not_a_failed_row(tmp_path, monkeypatch):
    import vpbi_cli.run.solve as runner_mod

    def broken(*a, **k):
        raise TypeError("a bug")

    monkeypatch.setattr(runner_mod, "solve", broken)  # inside a batch, after the checks
    # the crash log goes to the temporary folder: this test's, not the machine's
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    r = invoke("run", write(tmp_path, case_text()), "--out", tmp_path / "o")
    assert r.exit_code == 3 and "TypeError" in r.stderr
    logs = list(tmp_path.glob("vpbi-crash-*.log"))
    assert len(logs) == 1 and "TypeError: a bug" in logs[0].read_text()
    assert str(logs[0]) in r.stderr


def test_huge_road_band_is_exit_2(tmp_path):
    r = invoke("validate", write(tmp_path, case_text()), "--set", "roughness.n_min=1e306",
               "--set", "roughness.n_max=1e307", "--set", "roughness.class=B")
    assert r.exit_code == 2 and "less than or equal" in r.stderr


def test_vehicle_frequency_warning_only_when_the_user_should_act(tmp_path):
    """Issue 12: with generalized-alpha the stiff contact plate above the Nyquist frequency
    1/(2 dt) is damped by design: no warning. Newmark rings on it: a warning naming its
    fast root, c_p A / m_c = 5e7 · 0.04 / 9.6 kg · 1/2π ≈ 3.3e4 Hz (overdamped: a rate,
    not the 1161 Hz of the undamped plate). A partly resolved vehicle mode (the axle hop
    near 11 Hz at dt = 20 ms, between 1/(10 dt) = 5 Hz and 1/(2 dt) = 25 Hz) warns with
    either scheme."""
    p = write(tmp_path, case_text().replace("dt = 0.001", "dt = 0.0005"))
    assert "vehicle/pavement frequency" not in invoke("validate", p).stderr
    r = invoke("validate", p, "--set", "solver.scheme=newmark")
    assert "vehicle/pavement frequency 3.312e+04 Hz" in r.stderr
    r = invoke("validate", p, "--set", "solver.dt=0.02", "--set", "bridge.modes=1")
    assert r.exit_code == 0 and "vehicle/pavement frequency" in r.stderr


def test_large_grids_report_progress_while_checked(tmp_path, monkeypatch):
    import vpbi_cli.run.plan as runner_mod

    monkeypatch.setattr(runner_mod, "PLAN_CHUNK", 4)
    calls = []
    make_plan(load_case(write(tmp_path, case_text("false", SWEEP))),
              progress=lambda done, total: calls.append((done, total)))
    assert calls == [(4, 10), (8, 10)]
    r = invoke("validate", write(tmp_path, case_text("false", SWEEP), "b.toml"))
    assert "checking the grid: 4 of 10 points" in r.stderr


def test_summary_records_the_dt_and_modes_each_scenario_used(tmp_path):
    p = write(tmp_path, case_text("false", '[sweep]\n"bridge.modes" = [3, 5]\n'
                                           '"solver.dt" = [0.001, 0.0005]\n'))
    out = tmp_path / "o"
    assert invoke("run", p, "--out", out, "-q").exit_code == 0
    s = pd.read_parquet(out / "summary.parquet")
    assert s["modes"].tolist() == [3.0, 3.0, 5.0, 5.0]
    assert s["dt"].tolist() == [0.001, 0.0005, 0.001, 0.0005]
    meta = pyarrow_unit(out / "summary.parquet", "dt")
    assert meta == "s"


def pyarrow_unit(path, column):
    import pyarrow.parquet as pq

    return pq.read_schema(path).field(column).metadata[b"unit"].decode()


def test_dt_beyond_half_the_top_period_warns_once_with_a_stable_scheme(tmp_path):
    """Issue 12, item 2: with an unconditionally stable scheme a dt beyond T/2 of the top
    mode is an accuracy matter: one warning for the run (with the count of grid points), not
    a refusal. 18 m span, 10 modes: T_10 = 2π/ω_10 = 2π/(100 (π/18)² √(EI/m̄)) = 1.27 ms."""
    p = write(tmp_path, case_text("false", '[sweep]\nspan = [18.0, 19.0, 20.0]\n')
              .replace("modes = 4", "modes = 10"))
    r = invoke("validate", p, "--set", "solver.dt=0.001")
    assert r.exit_code == 0, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if "half the period of bridge mode 10" in ln]
    assert len(lines) == 1 and "[3 grid points]" in lines[0] and "(0.00127 s)" in lines[0]
    r = invoke("validate", p, "--set", "solver.dt=0.001", "--set", "solver.scheme=newmark",
               "--set", "solver.newmark_beta=0.0")
    assert r.exit_code == 2 and "conditionally stable" in r.stderr


def test_resolved_case_keeps_kp_of_a_rigid_base_with_a_swept_model(tmp_path):
    """A rigid base pavement whose model is swept: the spring_damper rows use the case's
    K_p, so case.toml must keep it (re-running it gives the same summary)."""
    p = write(tmp_path, case_text("false", '[pavement]\nmodel = "rigid"\nstiffness = 2e9\n'
                                           '[sweep]\n"pavement.model" = ["rigid", '
                                           '"spring_damper"]\n'))
    assert invoke("run", p, "--out", tmp_path / "a", "-q").exit_code == 0
    assert invoke("run", tmp_path / "a" / "case.toml", "--out", tmp_path / "b",
                  "-q").exit_code == 0
    a = pd.read_parquet(tmp_path / "a" / "summary.parquet")
    b = pd.read_parquet(tmp_path / "b" / "summary.parquet")
    assert a["pavement_stiffness"].iloc[1] == 2e9
    pd.testing.assert_frame_equal(a, b)


def test_default_batch_size_shrinks_to_fit_the_memory_limit(tmp_path, monkeypatch):
    # a grid whose default batch (256 where two of 512 do not fit) would hold more than the
    # limit is run in smaller batches instead of refused; an explicit --batch-size is still
    # checked as given
    from vpbi_cli.run.plan import batch_memory, fitting_batch_size, make_plan
    from vpbi_cli.study import checks
    from vpbi_cli.study.schema import load_case

    p = write(tmp_path, case_text("true", '[sweep]\nspan = { start = 20.0, stop = 34.0, '
                                          'step = 2.0 }\n'))  # 8 scenarios
    plan = make_plan(load_case(p))
    one = batch_memory(plan, 1)
    monkeypatch.setitem(checks.LIMITS, "batch_memory_bytes",
                        (3.5 * one, *checks.LIMITS["batch_memory_bytes"][1:]))
    n = fitting_batch_size(plan, 256)
    assert 1 <= n < 8 and batch_memory(plan, n) <= 3.5 * one < batch_memory(plan, n + 1)
    assert invoke("run", p, "--out", tmp_path / "o", "-q").exit_code == 0
    man = json.loads((tmp_path / "o" / "manifest.json").read_text())
    assert man["batch_size"] == n and man["batches_total"] == -(-8 // n)
    r = invoke("run", p, "--out", tmp_path / "x", "--batch-size", "8")
    assert r.exit_code == 2 and "--batch-size" in r.stderr


def test_default_batch_size_by_executor_and_memory(tmp_path, monkeypatch):
    """512 a batch for one local process where two such batches fit the memory limit (two
    in flight), else 256: several processes or Dask (each needs a batch of its own), or a
    grid whose batches of 512 would not fit twice; no more than the grid's scenarios."""
    from vpbi_cli.run.executor import (DEFAULT_BATCH, IN_FLIGHT, SMALL_BATCH,
                                       default_batch_size)
    from vpbi_cli.run.plan import batch_memory, make_plan
    from vpbi_cli.study import checks
    from vpbi_cli.study.schema import load_case

    # (histories on: a summary-only batch is counted as no memory)
    p = write(tmp_path, case_text("true", '[sweep]\nspeed_kmh = { start = 60.0, stop = 120.0, '
                                          'num = 1000 }\n'))  # 1000 scenarios
    plan = make_plan(load_case(p))
    assert plan.n_scenarios == 1000 and batch_memory(plan, 256) > 0
    assert (DEFAULT_BATCH, SMALL_BATCH) == (512, 256)
    assert default_batch_size(plan) == 512
    assert default_batch_size(plan, workers=2) == 256
    assert default_batch_size(plan, executor="dask") == 256
    # two batches of 512 just over the limit, one of 256 well within it
    limit = IN_FLIGHT * batch_memory(plan, 512) - 1
    monkeypatch.setitem(checks.LIMITS, "batch_memory_bytes",
                        (limit, *checks.LIMITS["batch_memory_bytes"][1:]))
    assert default_batch_size(plan) == 256
    (tmp_path / "few").mkdir()
    few = write(tmp_path / "few", case_text("false", '[sweep]\nspan = [20.0, 30.0]\n'))
    assert default_batch_size(make_plan(load_case(few))) == 2
