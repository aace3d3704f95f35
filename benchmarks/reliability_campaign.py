#!/usr/bin/env python3
"""Reliability campaign against vpbi's results integrity: kills, full disks, tampering,
concurrent runs, hostile input and odd environments, run as real processes with real
signals, real files and real mounts.

Every trial runs the `vpbi` command (`python -m vpbi_cli.cli`, PYTHONPATH=<tree>/src) in its
own temporary folder, beside sentinel "user files" vpbi did not write: one outside the
results folder, two in it once vpbi has made it (one with a vpbi-like name) and a symlink
in it to a user folder holding two more. Their presence and content are checked after the
trial. The tables a trial ends with are compared with a clean reference run of the same case
and batch size (cached), sorted by case_id, bit for bit for numbers.

Families (one function each; the seed picks each trial's variant and its parameters):
  kills         SIGKILL, SIGTERM or SIGINT (to the process, or to its group as Ctrl-C does)
                at a random moment of `vpbi run` (1 or 2 workers, or during --overwrite),
                then --resume; after SIGINT: exit 130 and a --resume hint that, run as
                printed via the shell, finishes the run. SIGKILL a 2-worker run of case A
                and at once --overwrite the folder with case B (A, another roughness.seed):
                B must equal B's reference; no worker of a killed run may outlive it.
  disk          ENOSPC on a small tmpfs (skipped if mount fails), EFBIG under RLIMIT_FSIZE:
                an exit other than 0, 1, 3 whose message names the path and the errno, then
                --resume once there is room.
  tamper        a flipped byte in a part (run killed first), in summary.parquet or
                histories.parquet; histories truncated or deleted; a summary row dropped or
                rows duplicated: `vpbi report` must refuse (exit 2, naming the file; with
                --force report with a warning) and --resume must rebuild. Manifest fields
                edited (batch_size 0 / -100 / "abc", case_sha256 an integer, grid 5,
                resolved_case "x") or its JSON truncated: exit 2, or exit 0 with the
                correct results.
  concurrency   two runs on one folder at once (one refused, exit 2 naming the holder);
                .vpbi.lock deleted under a run and a second run started; parts/ and report/
                symlinked to user folders; the profile file edited and restored during a
                run, then --resume (equal to a clean run on the original file).
  hostile       --set with newlines, huge and tiny numbers, NaN/inf, a thousand unknown
                keys, a BOM, non-ASCII and spaced --out names, --out onto a file, / or a
                FIFO, the case file a folder, a FIFO, empty or binary: exit 0 or 2, an exit-2
                message naming the key or file.
  environments  LC_ALL=C without UTF-8 mode and a non-ASCII --out (run and report), HOME
                and TMPDIR unwritable, stdout closed, broken pipes (| head -c1, | true), a
                pseudo-terminal, no TTY and stdin closed.

--quick runs a fixed, representative set of variants (FAMILIES below), the full campaign
every variant in an order the seed shuffles; --trials N cycles through either list. The
seed also picks each trial's parameters (case, batch size, moment, sizes, offsets); what a
race then does (how far a run has got when it is struck) still varies from run to run.

A trial is classified by the first of these that it shows (the columns of the tally):
  traceback         a Python traceback on stderr (or "Exception ignored in"), or exit 3
                    ("internal error ... a fault in vpbi"): every trial's fault is the
                    environment's or the input's
  hang              a command ran past --timeout, or a worker of a killed run lived on
  data loss         after the prescribed recovery (usually --resume) the folder lacks the
                    complete results (or holds wrong ones after a non-zero exit), or parts
                    the manifest recorded as done vanished
  foreign deletion  a sentinel file changed or vanished
  silent wrong      exit 0 with tables that differ from the reference, a report that
                    accepted a corrupted table, input that must be refused accepted with
                    exit 0, a second run that went ahead while the first held the folder
  clean             none of these
A trial the script could not set up (no tmpfs, a failed reference run, an error of this
script) is "skipped" with its reason and not counted. Expectations outside the columns (an
exit-2 message that does not name the file, no --resume hint, ...) are kept as notes.

Run from the repository root with the project's environment (its python runs the trials):
  python benchmarks/reliability_campaign.py --quick             # 2-5 variants a family
  python benchmarks/reliability_campaign.py                     # full: every variant
  python benchmarks/reliability_campaign.py --families kills,tamper --trials 20 --seed 7
  python benchmarks/reliability_campaign.py --src /path/to/tree --json campaign.json
Exit status: 0 every trial clean, 1 a failure column is not zero, 2 the campaign could not
start (bad options, the warm-up run failed). Needs psutil; root for the tmpfs variants.
Durations on the 2-core project machine: benchmarks/README.md.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import pty
import random
import re
import resource
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import psutil
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

KINDS = ("traceback", "hang", "data loss", "foreign deletion", "silent wrong")
COLUMNS = ("tried", "clean") + KINDS
BATCHES = (10, 20, 40)
REPORT_ARGS = ["--metrics", "daf", "--laws", "linear"]  # a short report (one plot)


class Skip(Exception):
    """The trial could not be set up (not vpbi's fault)."""


# ------------------------------------------------------------------------- cases

def case_toml(name: str) -> str:
    """A: 100 scenarios with histories; B: A with roughness.seed = 2; C: 200 without
    histories; P: 100 speeds over a profile file (road.csv); S: 20 scenarios."""
    real = {"A": 10, "B": 10, "C": 20, "S": 2}.get(name, 1)
    rough = ('profile_file = "road.csv"' if name == "P" else
             f'class = "B"\nseed = {2 if name == "B" else 1}\nrealizations = {real}')
    sweep = ("{ start = 40.0, stop = 139.0, step = 1.0 }" if name == "P" else
             "{ start = 40.0, stop = 130.0, step = 10.0 }")
    return f"""[study]
name = "camp"
[vehicle]
speed_kmh = 72.0
[bridge]
span = 20.0
modes = 4
[roughness]
{rough}
[solver]
dt = 0.002
approach_length = 10.0
[output]
histories = {'false' if name == 'C' else 'true'}
decimate = 10
[sweep]
speed_kmh = {sweep}
"""


def n_scenarios(name: str) -> int:
    return {"A": 100, "B": 100, "C": 200, "P": 100, "S": 20}[name]


def has_histories(name: str) -> bool:
    return name != "C"


def road_csv(edited: bool = False) -> str:
    """The profile of case P: x [m], elevation [m]; ``edited``: another road."""
    x = np.arange(-60.0, 200.0, 0.05)
    e = 1e-3 * np.sin(2 * np.pi * x / 7.3) + 4e-4 * np.sin(2 * np.pi * x / 1.1)
    if edited:
        e = 1.7 * e + 3e-4 * np.cos(2 * np.pi * x / 2.9)
    return "x,elevation\n" + "".join(f"{a:.4f},{b:.7f}\n" for a, b in zip(x, e))


def write_case(folder: Path, name: str, file: str = "case.toml") -> Path:
    (folder / file).write_text(case_toml(name))
    if name == "P":
        (folder / "road.csv").write_text(road_csv())
    return folder / file


# ------------------------------------------------------------------------- processes

@dataclass
class Run:
    cmd: str
    rc: int | None
    out: str
    err: str
    wall: float
    timed_out: bool = False

    def record(self) -> dict:
        return {"cmd": self.cmd, "rc": self.rc, "wall_s": round(self.wall, 2),
                "timed_out": self.timed_out, "stderr_tail": self.err[-1500:],
                "stdout_tail": self.out[-300:]}


class Proc:
    """One command started in its own session (so its group can be signalled and cleaned
    up); stdout and stderr go to files. ``kids`` collects its descendants as sampled."""

    def __init__(self, argv, cwd, env, log: Path, label: str, stdin=None, preexec=None,
                 std=None):
        self.label = label
        self.out_path, self.err_path = log.with_suffix(".out"), log.with_suffix(".err")
        with open(self.out_path, "wb") as out, open(self.err_path, "wb") as err:
            if std is not None:  # one fd for all three (a pty)
                stdin = out = err = std
            self.p = subprocess.Popen(argv, cwd=cwd, env=env, stdout=out, stderr=err,
                                      stdin=subprocess.DEVNULL if stdin is None else stdin,
                                      start_new_session=True, preexec_fn=preexec)
        self.t0 = time.monotonic()
        self.kids: dict[int, float] = {}

    def alive(self) -> bool:
        return self.p.poll() is None

    def sample(self) -> None:
        try:
            for c in psutil.Process(self.p.pid).children(recursive=True):
                self.kids[c.pid] = c.create_time()
        except psutil.Error:
            pass

    def signal(self, sig, group=False) -> None:
        try:
            os.killpg(self.p.pid, sig) if group else self.p.send_signal(sig)
        except ProcessLookupError:
            pass

    def kill_group(self) -> None:
        try:
            os.killpg(self.p.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass

    def finish(self, timeout: float) -> Run:
        timed_out = False
        try:
            self.p.wait(timeout=max(0.0, timeout - (time.monotonic() - self.t0)))
        except subprocess.TimeoutExpired:
            timed_out = True
            self.kill_group()
            self.p.wait()
        read = lambda p: p.read_bytes().decode("utf-8", "replace")  # noqa: E731
        return Run(self.label, self.p.returncode, read(self.out_path), read(self.err_path),
                   time.monotonic() - self.t0, timed_out)


def internal_error_summary(err: str) -> str:
    """What an exit 3 hid: the exception and where, from the log file the message names."""
    m = re.search(r"details: (\S+\.log)", err)
    text = ""
    if m:
        try:
            text = Path(m.group(1)).read_text(errors="replace")
        except OSError:
            pass
    return _exception_of(text) if "Traceback" in text else \
        (re.search(r"internal error \((.*)", err) or re.search(r"(.*)", err)).group(1)[:200]


def _exception_of(text: str) -> str:
    """The last exception line of a traceback and its innermost frame."""
    block = text[text.rfind("Traceback (most recent call last)"):]
    lines = block.splitlines()[1:]
    end = next((i for i, ln in enumerate(lines) if ln and not ln.startswith(" ")), None)
    exc = lines[end] if end is not None else "?"
    frames = re.findall(r'File "([^"]+)", line (\d+), in (\S+)', "\n".join(lines[:end]))
    where = f" at {Path(frames[-1][0]).name}:{frames[-1][1]} in {frames[-1][2]}" if frames else ""
    return f"{exc[:160]}{where}"


def traceback_in(err: str) -> str | None:
    if "Traceback (most recent call last)" in err:
        return "traceback: " + _exception_of(err)
    m = re.search(r"Exception ignored in.*\n(?:.*\n)*?(\w+Error: .*)", err)
    if m or "Exception ignored in" in err:
        return "'Exception ignored in' on stderr: " + (m.group(1) if m else "")[:160]
    return None


# ------------------------------------------------------------------------- tables

def read_sorted(path: Path, keys: list[str]) -> pa.Table:
    t = pq.read_table(path)
    return t.take(pc.sort_indices(t, sort_keys=[(k, "ascending") for k in keys]))


def table_diff(a: pa.Table, b: pa.Table) -> str | None:
    """None if equal: same columns and types, nulls in the same places, numbers bit for bit."""
    if sorted(a.column_names) != sorted(b.column_names):
        return (f"columns differ (extra {sorted(set(a.column_names) - set(b.column_names))}, "
                f"missing {sorted(set(b.column_names) - set(a.column_names))})")
    if a.num_rows != b.num_rows:
        return f"{a.num_rows} rows, the reference {b.num_rows}"
    ids = a.column("case_id").to_pylist() if "case_id" in a.column_names else None
    for name in b.column_names:
        x, y = a.column(name).combine_chunks(), b.column(name).combine_chunks()
        if x.type != y.type:
            return f"column {name} is {x.type}, the reference {y.type}"
        nx, ny = np.asarray(x.is_null()), np.asarray(y.is_null())
        if pa.types.is_floating(x.type) or pa.types.is_integer(x.type):
            fill = pa.scalar(0, x.type)
            vx = np.asarray(pc.fill_null(x, fill)).view(f"u{x.type.bit_width // 8}")
            vy = np.asarray(pc.fill_null(y, fill)).view(f"u{y.type.bit_width // 8}")
            bad = np.flatnonzero((vx != vy) | (nx != ny))
        else:
            bad = [i for i, (p, q) in enumerate(zip(x.to_pylist(), y.to_pylist())) if p != q]
        if len(bad):
            i = int(bad[0])
            at = f"case_id {ids[i]}" if ids else f"row {i}"
            return (f"{name} differs in {len(bad)} row(s) (first {at}: {x[i].as_py()!r}, "
                    f"reference {y[i].as_py()!r})")
    return None


def results_issues(out: Path, case: str) -> list[str]:
    """Why ``out`` does not hold the complete results of ``case`` (empty: it does)."""
    issues = []
    try:
        man = json.loads((out / "manifest.json").read_text())
        status = man.get("status") if isinstance(man, dict) else man
        if status != "complete":
            issues.append(f"manifest status {status!r}")
    except (OSError, ValueError) as exc:
        issues.append(f"manifest.json unreadable ({type(exc).__name__})")
    try:
        ids = pq.read_table(out / "summary.parquet").column("case_id")
        if sorted(ids.to_pylist()) != list(range(n_scenarios(case))):
            issues.append(f"summary.parquet holds {len(ids)} rows, not case_ids "
                          f"0..{n_scenarios(case) - 1} once each")
    except (OSError, pa.ArrowException, KeyError) as exc:
        issues.append(f"summary.parquet unreadable ({type(exc).__name__}: {str(exc)[:80]})")
    if has_histories(case):
        try:
            read_sorted(out / "histories.parquet", ["case_id", "t"])
        except (OSError, pa.ArrowException, KeyError) as exc:
            issues.append(f"histories.parquet unreadable ({type(exc).__name__})")
    return issues


def results_diff(out: Path, ref: Path, case: str) -> str | None:
    d = table_diff(read_sorted(out / "summary.parquet", ["case_id"]),
                   read_sorted(ref / "summary.parquet", ["case_id"]))
    if d:
        return f"summary.parquet: {d}"
    if has_histories(case):
        d = table_diff(read_sorted(out / "histories.parquet", ["case_id", "t"]),
                       read_sorted(ref / "histories.parquet", ["case_id", "t"]))
        if d:
            return f"histories.parquet: {d}"
    return None


def count_parts(out: Path) -> int:
    try:
        return sum(1 for _ in (out / "parts" / "summary").glob("part-*.parquet"))
    except OSError:
        return 0


def lock_holders(lock: Path) -> set[int]:
    """The pids holding a flock on the file at ``lock`` now (from /proc/locks)."""
    try:
        ino = os.stat(lock).st_ino
        lines = Path("/proc/locks").read_text().splitlines()
    except OSError:
        return set()
    return {int(f[4]) for f in (ln.split() for ln in lines)
            if len(f) > 5 and f[1] == "FLOCK" and f[5].endswith(f":{ino}")}


def read_manifest(out: Path) -> dict | None:
    try:
        man = json.loads((out / "manifest.json").read_text())
        return man if isinstance(man, dict) else None
    except (OSError, ValueError):
        return None


# ------------------------------------------------------------------------- campaign

@dataclass
class Ref:
    out: Path | None
    wall: float
    error: str | None = None


class Campaign:
    def __init__(self, src: Path, timeout: float, keep: bool):
        self.src = src
        self.timeout = timeout
        self.keep = keep
        self.work = Path(tempfile.mkdtemp(prefix="vpbi-campaign-"))
        self.bin = self.work / "bin"
        self.bin.mkdir()
        wrapper = self.bin / "vpbi"  # what a --resume hint run via the shell finds
        wrapper.write_text(f"#!/bin/sh\nexec {shlex.quote(sys.executable)} -m vpbi_cli.cli "
                           f"\"$@\"\n")
        wrapper.chmod(0o755)
        self.refs: dict[tuple, Ref] = {}
        self.mount_error: str | None = None

    def env(self, tmp: Path, **over) -> dict:
        env = dict(os.environ)
        env.update(PYTHONPATH=str(self.src), PATH=f"{self.bin}:{env.get('PATH', '')}",
                   TMPDIR=str(tmp))
        for k, v in over.items():
            if v is None:
                env.pop(k, None)
            else:
                env[k] = v
        return env

    def ref(self, case: str, batch: int) -> Ref:
        """The clean reference run of case at batch (made once)."""
        key = (case, batch)
        if key not in self.refs:
            d = self.work / "refs" / f"{case}-b{batch}"
            (d / "tmp").mkdir(parents=True)
            write_case(d, case)
            p = Proc(["vpbi", "run", "case.toml", "--out", "out", "--batch-size",
                      str(batch)], d, self.env(d / "tmp"), d / "log", "reference run")
            r = p.finish(max(self.timeout, 600))
            bad = (f"exit {r.rc}: {r.err[-300:]}" if r.rc != 0 else
                   "; ".join(results_issues(d / "out", case)) or None)
            self.refs[key] = Ref(d / "out", r.wall, bad)
        ref = self.refs[key]
        if ref.error:
            raise Skip(f"the reference run of case {case} (batch {batch}) failed: {ref.error}")
        return ref

    def close(self):
        if self.keep:
            print(f"work folder kept: {self.work}")
            return
        for line in Path("/proc/mounts").read_text().splitlines():
            mnt = line.split()[1].replace("\\040", " ")
            if mnt.startswith(str(self.work)):
                subprocess.run(["umount", "-l", mnt], capture_output=True)
        shutil.rmtree(self.work, ignore_errors=True)


class Trial:
    """One trial: its folder, its processes, its sentinels and what it found."""

    def __init__(self, camp: Campaign, family: str, index: int, seed: int):
        self.camp, self.family, self.index = camp, family, index
        self.rng = random.Random(f"{seed}/{family}/{index}")
        self.dir = camp.work / f"{family}-{index:02d}"
        self.tmp = self.dir / "tmp"
        self.tmp.mkdir(parents=True)
        self.variant, self.params = "", {}
        self.problems: list[tuple[str, str]] = []
        self.notes: list[str] = []
        self.steps: list[dict] = []
        self.skipped: str | None = None
        self.procs: list[Proc] = []
        self.cleanups: list = []
        self.sentinels: dict[Path, str] = {}  # path -> sha256 of content, or "->target"
        self.plant(self.dir / "user" / "data.csv")

    # -- findings
    def fail(self, kind: str, reason: str) -> None:
        assert kind in KINDS, kind
        self.problems.append((kind, reason))

    def note(self, text: str) -> None:
        self.notes.append(text)

    def classification(self) -> tuple[str, str]:
        for kind in KINDS:
            for k, reason in self.problems:
                if k == kind:
                    return kind, reason
        return "clean", ""

    # -- commands
    def spawn(self, args, *, cwd=None, env=None, shell=None, stdin=None, preexec=None,
              std=None) -> Proc:
        argv = ["bash", "-c", shell] if shell else ["vpbi", *args]
        label = shell or "vpbi " + " ".join(shlex.quote(str(a)) if len(str(a)) < 80 else
                                            f"<{len(str(a))} chars>" for a in args)
        p = Proc(argv, cwd or self.dir, env or self.camp.env(self.tmp),
                 self.dir / f"log{len(self.procs):02d}", label, stdin, preexec, std)
        self.procs.append(p)
        return p

    def finish(self, p: Proc, timeout=None, judge=True) -> Run:
        r = p.finish(timeout or self.camp.timeout)
        self.steps.append(r.record())
        if judge:
            self.judge(r)
        return r

    def vpbi(self, args, timeout=None, **kw) -> Run:
        return self.finish(self.spawn(args, **kw), timeout)

    def judge(self, r: Run) -> None:
        if r.timed_out:
            self.fail("hang", f"`{r.cmd}` still running after {self.camp.timeout:.0f} s")
        tb = traceback_in(r.err)
        if tb:
            self.fail("traceback", f"`{r.cmd}` (exit {r.rc}): {tb}")
        elif r.rc == 3:
            self.fail("traceback", f"`{r.cmd}` exit 3: {internal_error_summary(r.err)}")

    def complete_run(self, case: str, batch: int, out="out", file="case.toml") -> Run:
        """A run the trial starts from; Skip if it does not complete."""
        r = self.vpbi(["run", file, "--out", out, "--batch-size", str(batch)])
        if r.rc != 0 or results_issues(self.dir / out, case):
            raise Skip(f"the set-up run did not complete (exit {r.rc})")
        return r

    def resume(self, out="out", file="case.toml", **kw) -> Run:
        return self.vpbi(["run", file, "--out", out, "--resume"], **kw)

    # -- moments and signals
    def moment(self, case: str, batch: int) -> tuple:
        """When to strike: a random time within the reference run's length, or once k of
        the batches' parts are on disk."""
        if self.rng.random() < 0.5:
            return ("time", round(self.rng.uniform(0.3, self.camp.ref(case, batch).wall), 2))
        return ("parts", self.rng.randint(1, max(1, n_scenarios(case) // batch - 1)))

    def wait_for(self, p: Proc, out: Path, moment: tuple, limit=None) -> str:
        kind, val = moment
        t_end = time.monotonic() + (limit or self.camp.timeout)
        while p.alive() and time.monotonic() < t_end:
            p.sample()
            if kind == "time" and time.monotonic() - p.t0 >= val:
                break
            if kind == "parts" and count_parts(out) >= val:
                break
            time.sleep(0.01)
        p.sample()
        return (f"at {time.monotonic() - p.t0:.2f} s, {count_parts(out)} part(s) on disk"
                + ("" if p.alive() else ", the run had ended"))

    def check_orphans(self, p: Proc, since: float, after: float = 3.0) -> None:
        if not p.kids:
            return
        time.sleep(max(0.0, since + after - time.monotonic()))
        alive = []
        for pid, created in p.kids.items():
            try:
                q = psutil.Process(pid)
                if q.create_time() == created and q.status() != psutil.STATUS_ZOMBIE:
                    alive.append(f"{pid} ({' '.join(q.cmdline()[-2:])[:60]})")
                    q.kill()
            except psutil.Error:
                pass
        if alive:
            self.fail("hang", f"{len(alive)} process(es) of the killed run still alive "
                              f"{after:.0f} s later: {', '.join(alive)}")

    def check_reported_parts(self, out: Path, case: str) -> None:
        """Parts the manifest of an interrupted run records as done must be on disk."""
        man = read_manifest(out)
        if not man or man.get("status") != "running":
            return
        kinds = ("summary", "histories") if has_histories(case) else ("summary",)
        gone = [f"{k}/part-{b:06d}.parquet" for b in man.get("batches_done", [])
                for k in kinds if not (out / "parts" / k / f"part-{b:06d}.parquet").exists()]
        if gone:
            self.fail("data loss", f"manifest.json records batches as done whose parts are "
                                   f"gone: {', '.join(gone[:4])}")

    # -- sentinels
    def plant(self, path: Path, data: bytes | None = None) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        data = data if data is not None else (f"user file {path.name}\n".encode()
                                              + self.rng.randbytes(64))
        path.write_bytes(data)
        self.sentinels[path] = hashlib.sha256(data).hexdigest()

    def plant_link(self, link: Path, target: Path, removable: bool = False) -> None:
        """A symlink to a user folder. ``removable``: the link sits at a name vpbi writes
        (parts/, report/), where issue 31 has vpbi remove the link itself (never what it
        points to, whose files are sentinels of their own); it must not be changed."""
        link.symlink_to(target, target_is_directory=True)
        self.sentinels[link] = ("?->" if removable else "->") + str(target)

    def plant_results(self, out: Path) -> None:
        """User files in a results folder vpbi made (only then: in a new folder they would
        make vpbi refuse it), and a symlink to a user folder with a vpbi-like file in it."""
        if (out / "my notes.txt") in self.sentinels or read_manifest(out) is None:
            return
        self.plant(out / "my notes.txt")
        self.plant(out / "summary.parquet.bak")
        target = self.dir / "linked-user-folder"
        self.plant(target / "keep.txt")
        self.plant(target / "summary.parquet")
        self.plant_link(out / "linked", target)

    def check_sentinels(self) -> None:
        for path, want in self.sentinels.items():
            if want.startswith(("->", "?->")):
                gone_ok = want.startswith("?") and not os.path.lexists(path)
                ok = gone_ok or (path.is_symlink()
                                 and f"->{os.readlink(path)}" == want.lstrip("?"))
                what = "symlink removed or changed"
            else:
                try:
                    ok = hashlib.sha256(path.read_bytes()).hexdigest() == want
                    what = "content changed"
                except OSError:
                    ok, what = False, "vanished"
            if not ok:
                self.fail("foreign deletion", f"{path.relative_to(self.dir)}: {what}")

    # -- the verdict on a results folder
    def expect_reference(self, out: Path, case: str, batch: int, last: Run,
                         what="recovery") -> bool:
        """After the prescribed recovery ``last``: complete results equal to the reference
        (different ones are silent wrong after exit 0, else data loss: not recovered)."""
        issues = results_issues(out, case)
        if issues:
            self.fail("data loss", f"after the {what} `{last.cmd}` (exit {last.rc}): "
                                   f"{'; '.join(issues)}")
            return False
        diff = results_diff(out, self.camp.ref(case, batch).out, case)
        if diff:
            self.fail("silent wrong" if last.rc == 0 else "data loss",
                      f"after the {what} `{last.cmd}` (exit {last.rc}) the folder says "
                      f"complete but {diff}")
            return False
        return True

    def stop_processes(self) -> None:
        for p in self.procs:
            p.kill_group()
            for pid in p.kids:  # workers that left the group (none should)
                try:
                    psutil.Process(pid).kill()
                except psutil.Error:
                    pass

    def cleanup(self) -> None:
        """After the sentinels are checked: unmount what the trial mounted."""
        for fn in reversed(self.cleanups):
            try:
                fn()
            except Exception:  # noqa: BLE001  (a failed clean-up is not a finding)
                pass

    def record(self) -> dict:
        kind, reason = self.classification()
        return {"family": self.family, "trial": self.index, "variant": self.variant,
                "params": self.params, "classification": "skipped" if self.skipped and
                not self.problems else kind, "reason": reason or self.skipped or "",
                "problems": [{"kind": k, "reason": r} for k, r in self.problems],
                "notes": self.notes, "skipped": self.skipped, "steps": self.steps}


# ------------------------------------------------------------------------- 1. kills

KILL_VARIANTS = ["KILL", "TERM", "INT", "INT-group", "KILL-w2", "TERM-w2", "INT-group-w2",
                 "KILL-overwrite", "INT-overwrite", "KILL-w2-then-B"]


def fam_kills(t: Trial, variant: str) -> None:
    if variant == "KILL-w2-then-B":
        return kill_then_other_case(t)
    sig = getattr(signal, "SIG" + variant.split("-")[0])
    group, workers = "group" in variant, 2 if "w2" in variant else 1
    case, batch = t.rng.choice("AC"), t.rng.choice(BATCHES)
    out = t.rng.choice(["out", "out dir"]) if sig == signal.SIGINT else "out"
    write_case(t.dir, case)
    args = ["run", "case.toml", "--out", out, "--batch-size", str(batch), "--workers",
            str(workers)]
    if "overwrite" in variant:
        t.complete_run(case, batch, out)
        t.plant_results(t.dir / out)
        args.append("--overwrite")
    moment = t.moment(case, batch)
    t.params = dict(case=case, batch=batch, workers=workers, out=out, moment=moment,
                    group=group)
    p = t.spawn(args)
    t.params["struck"] = t.wait_for(p, t.dir / out, moment)
    p.signal(sig, group)
    struck = time.monotonic()
    run = t.finish(p, timeout=time.monotonic() - p.t0 + 30)
    t.check_orphans(p, struck)
    t.check_reported_parts(t.dir / out, case)
    t.plant_results(t.dir / out)
    if run.rc == 0:
        t.note("the run had finished before the signal")
    rec, what = None, "recovery"
    if sig == signal.SIGINT and run.rc not in (0, None):
        hint = re.search(r"finish the run with: (.+)", run.err)
        if run.rc != 130:
            t.note(f"SIGINT: exit {run.rc}, expected 130")
        elif not hint and read_manifest(t.dir / out):
            t.note("exit 130 without a --resume hint, though a manifest was written")
        if hint:
            rec = t.vpbi(None, shell=hint.group(1).strip())
            what = "printed --resume hint, run via the shell,"
    if rec is None:
        rec = t.resume(out)
    if not t.expect_reference(t.dir / out, case, batch, rec, what) and what != "recovery":
        again = t.resume(out)  # for the record: could a plain --resume have finished it?
        t.note(f"a plain --resume after the hint: exit {again.rc}, "
               f"{'; '.join(results_issues(t.dir / out, case)) or 'complete'}")


def kill_then_other_case(t: Trial) -> None:
    """SIGKILL a 2-worker run of A and --overwrite its folder with B at once: B's results
    must be B's alone, and no worker of A may live on."""
    batch = t.rng.choice(BATCHES[:2])
    write_case(t.dir, "A")
    write_case(t.dir, "B", "caseB.toml")
    t.params = dict(batch=batch, moment=("parts", 1))
    p = t.spawn(["run", "case.toml", "--out", "out", "--batch-size", str(batch),
                 "--workers", "2"])
    t.params["struck"] = t.wait_for(p, t.dir / "out", ("parts", 1))
    p.signal(signal.SIGKILL)
    struck = time.monotonic()
    t.finish(p)
    b = t.spawn(["run", "caseB.toml", "--out", "out", "--overwrite", "--batch-size",
                 str(batch)])
    t.check_orphans(p, struck)
    rb = t.finish(b)
    t.plant_results(t.dir / "out")
    time.sleep(1.0)  # a late orphan's write would land now
    if rb.rc != 0:
        rb = t.resume("out", "caseB.toml")
    t.expect_reference(t.dir / "out", "B", batch, rb)


# ------------------------------------------------------------------------- 2. disk

DISK_VARIANTS = ["tmpfs", "tmpfs-w2", "fsize"]


def fam_disk(t: Trial, variant: str) -> None:
    case, batch = t.rng.choice("AAC"), t.rng.choice(BATCHES)
    write_case(t.dir, case)
    workers = "2" if variant.endswith("w2") else "1"
    # sizes that run out part-way: the results take about twice their final size at the
    # merge (parts and merged files side by side); the largest file alone for EFBIG
    sizes = [f.stat().st_size for f in t.camp.ref(case, batch).out.iterdir() if f.is_file()]
    if variant.startswith("tmpfs"):
        mnt = t.dir / "mnt"
        size_k = t.rng.randint(16, max(17, int(1.8 * sum(sizes) / 1024)))
        mount_tmpfs(t, mnt, size_k)
        out, preexec, words = mnt / "out", None, ("No space left", "ENOSPC", "rrno 28")
        t.params = dict(case=case, batch=batch, tmpfs_kib=size_k, workers=workers)
    else:
        limit = t.rng.randint(20_000, max(20_001, int(0.95 * max(sizes))))
        out, words = t.dir / "out", ("too large", "EFBIG", "rrno 27")

        def preexec():
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

        t.params = dict(case=case, batch=batch, rlimit_fsize=limit)
    run = t.vpbi(["run", "case.toml", "--out", str(out), "--batch-size", str(batch),
                  "--workers", workers], preexec=preexec)
    if run.rc == 0:
        t.note("the run completed: the limit was not reached")
    elif run.rc == 1:
        t.note("exit 1 (scenarios failed) for a full disk, expected an error exit")
    elif run.rc not in (3, None):
        if str(out.parent) not in run.err:
            t.note(f"exit {run.rc}: the message does not name the path")
        if not any(w in run.err for w in words):
            t.note(f"exit {run.rc}: the message does not name the errno ({words[0]})")
    if variant.startswith("tmpfs"):
        subprocess.run(["mount", "-o", "remount,size=256m", str(mnt)], check=True)
    t.plant_results(out)
    rec = t.vpbi(["run", "case.toml", "--out", str(out), "--resume"])
    t.expect_reference(out, case, batch, rec)


def mount_tmpfs(t: Trial, mnt: Path, size_k: int) -> None:
    if t.camp.mount_error:
        raise Skip(t.camp.mount_error)
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_k}k", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        t.camp.mount_error = f"mount -t tmpfs failed: {r.stderr.strip()[:200]}"
        raise Skip(t.camp.mount_error)
    t.cleanups.append(lambda: subprocess.run(["umount", "-l", str(mnt)],
                                             capture_output=True))


# ------------------------------------------------------------------------- 3. tamper

TAMPER_VARIANTS = ["flip-part", "flip-summary", "flip-histories", "truncate-histories",
                   "delete-histories", "drop-row", "duplicate-rows",
                   "manifest:batch_size=0", "manifest:batch_size=-100",
                   "manifest:batch_size=abc", "manifest:case_sha256=int", "manifest:grid=5",
                   "manifest:resolved_case=x", "manifest:truncated"]


def fam_tamper(t: Trial, variant: str) -> None:
    batch = t.rng.choice(BATCHES)
    write_case(t.dir, "A")
    t.params = dict(case="A", batch=batch)
    out = t.dir / "out"
    if variant == "flip-part":
        return tamper_part(t, out, batch)
    if variant.startswith("manifest:"):
        return tamper_manifest(t, out, batch, variant.split(":", 1)[1])
    t.complete_run("A", batch)
    t.plant_results(out)
    name = "summary.parquet" if variant in ("flip-summary", "drop-row", "duplicate-rows") \
        else "histories.parquet"
    path = out / name
    if variant.startswith("flip"):
        t.params["offset"] = flip_byte(t, path)
    elif variant == "truncate-histories":
        size = path.stat().st_size
        t.params["kept_bytes"] = keep = t.rng.randint(size // 10, size - 1)
        os.truncate(path, keep)
    elif variant == "delete-histories":
        path.unlink()
    else:
        tab = pq.read_table(path)
        i = t.rng.randrange(tab.num_rows - 3)
        t.params["row"] = i
        tab = (pa.concat_tables([tab.slice(0, i), tab.slice(i + 1)]) if variant == "drop-row"
               else pa.concat_tables([tab, tab.slice(i, 3)]))
        pq.write_table(tab, path)
    benign = tamper_is_benign(t, path, name)
    rep = t.vpbi(["report", "out", *REPORT_ARGS])
    if rep.rc == 0 and not benign:
        t.fail("silent wrong", f"`vpbi report` exit 0 on a {variant} {name}")
    elif rep.rc == 2 and name not in rep.err:
        t.note(f"report exit 2 without naming {name}")
    forced = t.vpbi(["report", "out", "--force", *REPORT_ARGS])
    if "No such option" in forced.err:
        t.note("`vpbi report` has no --force option")
    elif forced.rc == 0 and not benign and "warning" not in forced.err.lower():
        t.fail("silent wrong", f"`vpbi report --force` exit 0 on a {variant} {name} "
                               f"without a warning")
    t.expect_reference(out, "A", batch, t.resume())


def flip_byte(t: Trial, path: Path) -> int:
    data = bytearray(path.read_bytes())
    i = t.rng.randrange(len(data))
    data[i] ^= 0xFF
    path.write_bytes(bytes(data))
    return i


def tamper_is_benign(t: Trial, path: Path, name: str) -> bool:
    """A flip that leaves the table as pyarrow reads it equal to the reference."""
    try:
        keys = ["case_id"] if name == "summary.parquet" else ["case_id", "t"]
        same = table_diff(read_sorted(path, keys),
                          read_sorted(t.camp.ref("A", t.params["batch"]).out / name, keys))
        t.params["benign"] = same is None
    except (OSError, pa.ArrowException, ValueError):
        t.params["benign"] = False
    return t.params["benign"]


def tamper_part(t: Trial, out: Path, batch: int) -> None:
    k = t.rng.randint(2, max(2, 100 // batch - 2))
    p = t.spawn(["run", "case.toml", "--out", "out", "--batch-size", str(batch)])
    t.params["struck"] = t.wait_for(p, out, ("parts", k))
    p.signal(signal.SIGKILL)
    t.finish(p)
    parts = sorted((out / "parts").glob("*/part-*.parquet"))
    if not parts or read_manifest(out) is None:
        raise Skip("the run ended before it was killed with parts on disk")
    t.plant_results(out)
    part = t.rng.choice(parts)
    t.params.update(part=str(part.relative_to(out)), offset=flip_byte(t, part))
    t.expect_reference(out, "A", batch, t.resume())


def tamper_manifest(t: Trial, out: Path, batch: int, edit: str) -> None:
    interrupted = t.rng.random() < 0.5
    t.params.update(edit=edit, interrupted=interrupted)
    if interrupted:
        p = t.spawn(["run", "case.toml", "--out", "out", "--batch-size", str(batch)])
        t.wait_for(p, out, ("parts", 2))
        p.signal(signal.SIGKILL)
        t.finish(p)
        if read_manifest(out) is None or read_manifest(out).get("status") != "running":
            raise Skip("the run ended before it was killed")
    else:
        t.complete_run("A", batch)
    t.plant_results(out)
    path = out / "manifest.json"
    text = path.read_text()
    if edit == "truncated":
        path.write_text(text[: t.rng.randrange(1, len(text) - 1)])
    else:
        key, val = edit.split("=")
        man = json.loads(text)
        man[key] = {"0": 0, "-100": -100, "5": 5, "int": 12345}.get(val, val)
        path.write_text(json.dumps(man, indent=2))
    if not interrupted:
        t.vpbi(["report", "out", *REPORT_ARGS])  # exit 0 or 2; 3 or a traceback is judged
    rec = t.resume()
    if rec.rc == 0:
        t.note("--resume accepted the tampered manifest (exit 0)")
        t.expect_reference(out, "A", batch, rec, "resume of the tampered folder")
    elif rec.rc == 2 and "manifest" not in rec.err:
        t.note("resume exit 2 without naming manifest.json")
    elif rec.rc not in (2, 3, None):
        t.note(f"resume of a tampered manifest: exit {rec.rc}")


# ------------------------------------------------------------------------- 4. concurrency

CONCURRENCY_VARIANTS = ["two-runs", "lock-deleted", "parts-symlink", "report-symlink",
                        "profile-edited"]


def fam_concurrency(t: Trial, variant: str) -> None:
    {"two-runs": two_runs, "lock-deleted": lock_deleted, "parts-symlink": parts_symlink,
     "report-symlink": report_symlink, "profile-edited": profile_edited}[variant](t)


def two_runs(t: Trial) -> None:
    batch, second = t.rng.choice(BATCHES[:2]), t.rng.choice(["", "--resume", "--overwrite"])
    write_case(t.dir, "C")
    out = t.dir / "out"
    t.params = dict(case="C", batch=batch, second=second)
    args = ["run", "case.toml", "--out", "out", "--batch-size", str(batch)]
    p1 = t.spawn(args)
    t.wait_for(p1, out, ("parts", t.rng.randint(0, 3)))
    p2 = t.spawn(args + ([second] if second else []))
    held = True  # the first run held the folder's lock all through the second's life
    while p2.alive():
        held &= p1.p.pid in lock_holders(out / ".vpbi.lock")
        time.sleep(0.01)
    r2, r1 = t.finish(p2), t.finish(p1)
    t.params.update(first_exit=r1.rc, second_exit=r2.rc, first_held_lock_throughout=held)
    if r2.rc == 0 and held:
        t.fail("silent wrong", f"`{r2.cmd}` exit 0 while the first run held the folder")
    elif r2.rc == 2 and held and not re.search(r"pid \d+", r2.err):
        t.note("the refused run's message does not name the holder (pid)")
    t.plant_results(out)
    t.expect_reference(out, "C", batch, t.resume(), "final --resume")


def lock_deleted(t: Trial) -> None:
    """A second run after the lock file was deleted under the first: refused, or the
    folder ends with one case's results, never a mix."""
    batch, second = t.rng.choice(BATCHES[:2]), t.rng.choice(["B", "A"])
    write_case(t.dir, "A")
    write_case(t.dir, second, "case2.toml")
    out = t.dir / "out"
    t.params = dict(batch=batch, second_case=second)
    p1 = t.spawn(["run", "case.toml", "--out", "out", "--batch-size", str(batch)])
    t.wait_for(p1, out, ("parts", 1))
    (out / ".vpbi.lock").unlink(missing_ok=True)
    r2 = t.vpbi(["run", "case2.toml", "--out", "out", "--overwrite", "--batch-size",
                 str(batch)])
    r1 = t.finish(p1)
    t.params.update(first_exit=r1.rc, second_exit=r2.rc)
    man = read_manifest(out) or {}
    seed = man.get("resolved_case", {}).get("roughness", {}).get("seed") \
        if isinstance(man.get("resolved_case"), dict) else None
    owner = "B" if seed == 2 else "A"
    t.params["folder_case"] = owner
    t.plant_results(out)
    if results_issues(out, owner):
        last = t.resume("out", "case.toml" if owner == "A" else "case2.toml")
    else:
        last = r1 if owner == "A" else r2
    t.expect_reference(out, owner, batch, last)


def _linked_folder(t: Trial, name: str, files: list[str]):
    """A complete run of case A whose ``name`` folder (parts, report) is a symlink to a
    user folder holding ``files``; returns (batch, out)."""
    batch = t.rng.choice(BATCHES)
    write_case(t.dir, "A")
    out = t.dir / "out"
    t.params = dict(case="A", batch=batch)
    t.complete_run("A", batch)
    t.plant_results(out)
    user = t.dir / f"user-{name}"
    for f in files:
        t.plant(user / f)
    t.plant_link(out / name, user, removable=True)
    return batch, out


def _overwrite_then_expect(t: Trial, batch: int, out: Path, name: str) -> None:
    r = t.vpbi(["run", "case.toml", "--out", "out", "--overwrite", "--batch-size",
                str(batch)])
    if r.rc == 0:
        t.expect_reference(out, "A", batch, r)
    elif r.rc == 2 and name not in r.err:
        t.note(f"exit 2 without naming {name}")


def parts_symlink(t: Trial) -> None:
    batch, out = _linked_folder(t, "parts", ["summary/part-000001.parquet",
                                             "histories/part-000002.parquet"])
    _overwrite_then_expect(t, batch, out, "parts")


def report_symlink(t: Trial) -> None:
    # notes.md, and the user's own report.md, named like vpbi's
    batch, out = _linked_folder(t, "report", ["notes.md", "report.md"])
    rep = t.vpbi(["report", "out", *REPORT_ARGS])
    t.params["report_exit"] = rep.rc
    _overwrite_then_expect(t, batch, out, "report")


def profile_edited(t: Trial) -> None:
    """Edit road.csv in place during the run, restore it, --resume: the results must be
    those of the original file."""
    batch, workers = t.rng.choice(BATCHES[:2]), t.rng.choice(["1", "2"])
    write_case(t.dir, "P")
    out, road = t.dir / "out", t.dir / "road.csv"
    held = round(t.rng.uniform(0.05, 0.8), 2)
    t.params = dict(case="P", batch=batch, workers=workers, edited_for_s=held)
    p = t.spawn(["run", "case.toml", "--out", "out", "--batch-size", str(batch),
                 "--workers", workers])
    t.params["edited"] = t.wait_for(p, out, ("parts", t.rng.randint(1, 4)))
    road.write_text(road_csv(edited=True))
    time.sleep(held)
    road.write_text(road_csv())
    r = t.finish(p)
    t.params["run_exit"] = r.rc
    t.plant_results(out)
    t.expect_reference(out, "P", batch, t.resume() if r.rc != 0 else r)


# ------------------------------------------------------------------------- 5. hostile

def hostile_variants() -> dict:
    """name -> (how to build the command, names its exit-2 message should hold, what exit
    0 means: "ref" the results must equal case S's, "any" accepted, "never" wrong)."""
    def run(*extra, out="out"):
        return lambda t: ["run", "case.toml", "--out", out, "--batch-size", "10", *extra]

    def sets(key, value, *extra):
        return run("--set", f"{key}={value}", *extra)

    def junk_file(t):
        keys = "".join(f"k{i} = {i}\n" for i in range(2000))
        (t.dir / "case.toml").write_text(case_toml("S") + "[junk]\n" + keys)
        return run()(t)

    def bom(t):
        (t.dir / "case.toml").write_text("\ufeff" + case_toml("S"), encoding="utf-8")
        return run()(t)

    def out_file(*extra):
        def build(t):
            t.plant(t.dir / "afile")
            return run(*extra, out="afile")(t)
        return build

    def out_fifo(t):
        os.mkfifo(t.dir / "fifo")
        return run(out="fifo")(t)

    def case_is(kind):
        def build(t):
            p = t.dir / "case.toml"
            p.unlink()
            if kind == "dir":
                p.mkdir()
            elif kind == "fifo":
                os.mkfifo(p)
            else:
                p.write_bytes(b"" if kind == "empty" else t.rng.randbytes(4096))
            return run()(t)
        return build

    def many_sets(t):
        args = run()(t)
        for i in range(1000):
            args += ["--set", f"junk.k{i}={i}"]
        return args

    return {
        "set-newline-in-value": (sets("bridge.span", '30\n[study]\nname = "evil"'),
                                 ["bridge.span"], "never"),
        "set-newline-in-key": (sets("bridge.\nspan", "30"), ["span"], "any"),
        "dt-1e308": (sets("solver.dt", "1e308"), ["solver.dt"], "any"),
        "dt-1e-300-force": (sets("solver.dt", "1e-300", "--force"), ["solver.dt"], "any"),
        "speed-1e-300": (sets("vehicle.speed_kmh", "1e-300"), ["speed"], "any"),
        "speed-1e-300-force": (sets("vehicle.speed_kmh", "1e-300", "--force"), ["speed"],
                               "any"),
        "span-1e308": (sets("bridge.span", "1e308"), ["bridge.span"], "any"),
        "speed-nan": (sets("vehicle.speed_kmh", "nan"), ["speed_kmh"], "never"),
        "span-inf": (sets("bridge.span", "inf"), ["bridge.span"], "never"),
        "stiffness--inf": (sets("pavement.stiffness", "-inf"), ["pavement.stiffness"],
                           "never"),
        "set-100kB-value": (sets("study.description", "x" * 100_000), ["description"], "ref"),
        "1000-unknown-sets": (many_sets, ["junk"], "never"),
        "2000-unknown-keys": (junk_file, ["junk"], "never"),
        "bom": (bom, ["case.toml"], "ref"),
        "out-non-ascii": (run(out="résultats ü 測試"), [], "ref"),
        "out-spaces": (run(out="my results folder"), [], "ref"),
        "out-onto-file": (out_file(), ["afile"], "never"),
        "out-onto-file-overwrite": (out_file("--overwrite"), ["afile"], "never"),
        "out-root": (run(out="/"), ["/"], "never"),
        "out-fifo": (out_fifo, ["fifo"], "never"),
        "case-is-dir": (case_is("dir"), ["case.toml"], "never"),
        "case-is-fifo": (case_is("fifo"), ["case.toml"], "never"),
        "case-empty": (case_is("empty"), ["case.toml"], "never"),
        "case-binary": (case_is("binary"), ["case.toml"], "never"),
    }


HOSTILE = hostile_variants()


def fam_hostile(t: Trial, variant: str) -> None:
    build, names, on_zero = HOSTILE[variant]
    write_case(t.dir, "S")
    args = build(t)
    r = t.vpbi(args)
    t.params = dict(exit=r.rc)
    if r.rc == 2:
        if names and not any(n.lower() in r.err.lower() for n in names):
            t.note(f"exit 2 without naming {' or '.join(names)}: {r.err.strip()[-160:]!r}")
    elif r.rc == 0:
        out = t.dir / args[args.index("--out") + 1]
        if on_zero == "never":
            t.fail("silent wrong", f"exit 0: accepted ({variant})")
        elif on_zero == "ref":
            t.expect_reference(out, "S", 10, r, "run")
    elif r.rc not in (3, None) and not r.timed_out:
        t.note(f"exit {r.rc}, expected 0 or 2")


# ------------------------------------------------------------------------- 6. environments

ENV_VARIANTS = ["C-locale", "home-unwritable", "tmpdir-unwritable", "stdout-closed",
                "pipe-head-run", "pipe-true-run", "pipe-head-schema", "pty", "no-tty"]


def fam_environments(t: Trial, variant: str) -> None:
    batch = t.rng.choice(BATCHES)
    write_case(t.dir, "A")
    out_name = "résultats-ü" if variant == "C-locale" else "out"
    out = t.dir / out_name
    run_args = ["run", "case.toml", "--out", out_name, "--batch-size", str(batch)]
    env, kw = {}, {}
    t.params = dict(case="A", batch=batch)
    if variant == "C-locale":
        env = dict(LC_ALL="C", LANG="C", PYTHONUTF8="0", PYTHONCOERCECLOCALE="0",
                   PYTHONIOENCODING=None)
    elif variant == "home-unwritable":
        env = dict(HOME="/nonexistent", MPLCONFIGDIR=None, XDG_CACHE_HOME=None)
    elif variant == "tmpdir-unwritable":
        t.plant(t.dir / "not-a-dir")  # root ignores modes: a file is what cannot be written
        env = dict(TMPDIR=str(t.dir / "not-a-dir" / "tmp"))
    elif variant == "stdout-closed":
        run_args.append("--json")
        kw["preexec"] = lambda: os.close(1)
    elif variant == "no-tty":
        env = dict(TERM=None)
        kw["preexec"] = lambda: os.close(0)
    if variant.startswith("pipe-"):
        cmd = ("vpbi schema" if variant.endswith("schema") else
               "vpbi " + " ".join(map(shlex.quote, run_args)) + " --json")
        cmd += " | head -c1" if "head" in variant else " | true"
        r = t.vpbi(None, shell=f"{cmd}; exit ${{PIPESTATUS[0]}}")
        t.params["exit"] = r.rc
        if not variant.endswith("schema"):
            t.expect_reference(out, "A", batch, r, "run")
        return
    if variant == "pty":
        r = run_on_pty(t, run_args)
    else:
        r = t.vpbi(run_args, env=t.camp.env(t.tmp, **env), **kw)
    t.params["exit"] = r.rc
    if not t.expect_reference(out, "A", batch, r, "run"):
        return
    if variant in ("C-locale", "home-unwritable", "tmpdir-unwritable", "no-tty"):
        rep = t.vpbi(["report", out_name, *REPORT_ARGS], env=t.camp.env(t.tmp, **env), **kw)
        t.params["report_exit"] = rep.rc
        if rep.rc != 0:
            t.note(f"report exit {rep.rc}: {rep.err.strip()[-160:]!r}")


def run_on_pty(t: Trial, args) -> Run:
    """stdin, stdout and stderr on a pseudo-terminal (the progress bar's path)."""
    master, slave = pty.openpty()
    p = t.spawn(args, std=slave)
    os.close(slave)
    chunks = []

    def drain():
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:
                return
            if not data:
                return
            chunks.append(data)

    th = threading.Thread(target=drain, daemon=True)
    th.start()
    r = t.finish(p, judge=False)
    th.join(5)
    os.close(master)
    r.err = b"".join(chunks).decode("utf-8", "replace")
    t.steps[-1]["stderr_tail"] = r.err[-1500:]
    t.judge(r)
    return r


# ------------------------------------------------------------------------- runner

FAMILIES = {  # name -> (function, every variant, the --quick ones: one of each kind)
    "kills": (fam_kills, KILL_VARIANTS, ["INT", "KILL-w2-then-B", "TERM"]),
    "disk": (fam_disk, DISK_VARIANTS, ["tmpfs", "fsize"]),
    "tamper": (fam_tamper, TAMPER_VARIANTS, ["flip-part", "drop-row",
                                             "manifest:batch_size=0"]),
    "concurrency": (fam_concurrency, CONCURRENCY_VARIANTS, ["two-runs", "parts-symlink",
                                                            "profile-edited"]),
    "hostile": (fam_hostile, list(HOSTILE), ["set-newline-in-value", "speed-nan",
                                             "out-onto-file", "case-is-fifo", "bom"]),
    "environments": (fam_environments, ENV_VARIANTS, ["C-locale", "pipe-true-run",
                                                      "home-unwritable"]),
}


def run_trial(camp: Campaign, family: str, index: int, variant: str, seed: int) -> dict:
    t = Trial(camp, family, index, seed)
    t.variant = variant
    try:
        FAMILIES[family][0](t, variant)
    except Skip as exc:
        t.skipped = str(exc)
    except Exception:  # noqa: BLE001  (this script's own error: not vpbi's)
        t.skipped = "campaign script error: " + traceback.format_exc(limit=4)[-600:]
    finally:
        t.stop_processes()
    t.check_sentinels()
    t.cleanup()
    if t.skipped and t.problems:
        t.note(f"then skipped: {t.skipped}")
    return t.record()


def warm_up(camp: Campaign) -> None:
    """Compile (or load) the kernels of the tree under test once, outside any trial."""
    print(f"warming up {camp.src} (the first run compiles the kernels)...", flush=True)
    camp.ref("A", 10)


def tally(records: list[dict]) -> dict:
    row = dict.fromkeys(COLUMNS + ("skipped",), 0)
    for r in records:
        c = r["classification"]
        if c == "skipped":
            row["skipped"] += 1
        else:
            row["tried"] += 1
            row[c] += 1
    return row


def print_table(tallies: dict) -> None:
    cols = COLUMNS + ("skipped",)
    w = max(len(f) for f in tallies)
    print(f"{'family':<{w}}  " + "  ".join(f"{c:>{max(5, len(c))}}" for c in cols))
    for fam, row in tallies.items():
        print(f"{fam:<{w}}  " + "  ".join(f"{row[c]:>{max(5, len(c))}}" for c in cols))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--families", default=",".join(FAMILIES),
                    help=f"comma-separated, of: {', '.join(FAMILIES)}")
    ap.add_argument("--quick", action="store_true", help="a few representative variants "
                                                         "per family")
    ap.add_argument("--trials", type=int, help="trials per family, cycling through the "
                                               "variants (default: each variant once)")
    ap.add_argument("--src", type=Path, default=Path(__file__).resolve().parents[1],
                    help="the tree to test (its src/ goes on PYTHONPATH)")
    ap.add_argument("--json", type=Path, help="write tallies and per-trial records here")
    ap.add_argument("--timeout", type=float, default=60.0,
                    help="seconds a command may run before it counts as a hang")
    ap.add_argument("--keep", action="store_true", help="keep the work folder")
    args = ap.parse_args(argv)
    families = [f.strip() for f in args.families.split(",") if f.strip()]
    unknown = [f for f in families if f not in FAMILIES]
    if unknown:
        ap.error(f"unknown families {unknown}; known: {', '.join(FAMILIES)}")
    src = args.src.resolve()
    src = src / "src" if (src / "src" / "vpbi_cli").is_dir() else src
    if not (src / "vpbi_cli").is_dir():
        ap.error(f"--src {args.src}: no vpbi_cli package in it or in its src/")
    camp = Campaign(src, args.timeout, args.keep)
    t_start = time.monotonic()
    try:
        try:
            warm_up(camp)
        except Skip as exc:
            print(f"campaign cannot start: {exc}", file=sys.stderr)
            return 2
        records, tallies = [], {}
        for fam in families:
            variants = list(FAMILIES[fam][2 if args.quick else 1])
            if not args.quick:
                random.Random(f"{args.seed}/{fam}").shuffle(variants)
            n = args.trials or len(variants)
            fam_records = []
            for i in range(n):
                rec = run_trial(camp, fam, i, variants[i % len(variants)], args.seed)
                fam_records.append(rec)
                why = rec["reason"].replace("\n", " ")[:220]
                print(f"[{fam} {i + 1}/{n}] {rec['variant']}: {rec['classification']}"
                      + (f" - {why}" if why else ""), flush=True)
            records += fam_records
            tallies[fam] = tally(fam_records)
        tallies["total"] = tally(records)
    finally:
        camp.close()
    wall = time.monotonic() - t_start
    print()
    print_table(tallies)
    for r in records:
        if r["notes"]:
            print(f"  note [{r['family']} {r['trial'] + 1} {r['variant']}]: "
                  + "; ".join(n.replace("\n", " ")[:200] for n in r["notes"]))
    print(f"{len(records)} trials in {wall:.0f} s (seed {args.seed}, tree {src})")
    if args.json:
        args.json.write_text(json.dumps({"seed": args.seed, "src": str(src),
                                         "wall_s": round(wall, 1), "tallies": tallies,
                                         "trials": records}, indent=2, default=str))
    return 1 if any(tallies["total"][k] for k in KINDS) else 0


if __name__ == "__main__":
    sys.exit(main())
