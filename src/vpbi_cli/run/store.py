"""Results folder: Parquet parts per batch, manifest, atomic writes, resume.

results/<study>/
  manifest.json      tool version, case SHA-256, resolved case, grid, timings, batches done
  case.toml          the resolved case (tomli-w), re-runnable as it is
  summary.parquet    one row per scenario (written when the run completes)
  histories.parquet  long format (when output.histories)
  parts/summary/part-NNNNNN.parquet, parts/histories/part-NNNNNN.parquet
                     one Parquet dataset per table while a run is in progress, each batch
                     written by whichever process solved it (removed at the end)
  .vpbi.lock         the lock a run holds on the folder

vpbi writes only into a new or empty folder or one holding its own manifest.json, and
removes only files it writes, by name (anything else in the folder stays).

Every file is written to a temporary name in the same folder and renamed into place, so a
reader never sees half a file and an interrupted run leaves only whole parts behind.
"""

from __future__ import annotations

import json
import os
import re
import stat
import tempfile
import threading
import time
from collections import OrderedDict
from pathlib import Path

import pyarrow as pa
import pyarrow.compute  # noqa: F401  (pa.compute.unique)
import pyarrow.parquet as pq

from ..study.schema import CaseError, read_user_file
from . import columns

SUMMARY = "summary.parquet"
HISTORIES = "histories.parquet"
MANIFEST = "manifest.json"
CASE_TOML = "case.toml"
PARTS = "parts"
LOCK = ".vpbi.lock"
LOCK_TRIES = 25  # x 20 ms


def _read_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# read once, at import: setting and restoring it from two threads (two batches in flight,
# run/executor) could leave a file, or the process, with a mask of 0
_UMASK = _read_umask()


def _tmp_beside(path: Path) -> tuple[int, str]:
    """A temporary file next to ``path`` with the usual permissions (mkstemp makes 0600)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.chmod(tmp, 0o666 & ~_UMASK)
    return fd, tmp


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path = Path(path)
    fd, tmp = _tmp_beside(path)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_table(path: Path, table: pa.Table) -> None:
    path = Path(path)
    fd, tmp = _tmp_beside(path)
    os.close(fd)
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def with_units(table: pa.Table, units: dict, kind: str = "summary") -> pa.Table:
    """Attach {"unit": ...} field metadata (and a schema-level units map): from ``units``,
    else from the column contract (run/columns.py)."""
    fields, found = [], {}
    for f in table.schema:
        u = units.get(f.name) or columns.unit(f.name, kind)
        if u is not None:
            found[f.name] = u
        fields.append(f.with_metadata({"unit": u}) if u is not None else f)
    meta = {b"vpbi.units": json.dumps(found).encode()}
    return table.cast(pa.schema(fields, metadata=meta))


class FolderLock:
    """An exclusive OS lock (flock) on RESULTS/.vpbi.lock, held while a run uses the folder.

    The kernel drops it when the process dies, so a crashed run never blocks the next one;
    the file keeps the holder's pid and start time for the message a second run gets, and
    is emptied on a clean release, so content found on taking the lock means the last
    holder died (a stale lock, reported in ``stale``). The file itself is never removed:
    unlinking a lock file lets two processes lock two different files."""

    def __init__(self, root: Path):
        self.path = Path(root) / LOCK
        self.fd = None
        self.stale = None

    def acquire(self) -> "FolderLock":
        import fcntl
        import socket

        fd = _open_lock_file(self.path, os.O_RDWR | os.O_CREAT)
        for attempt in range(LOCK_TRIES):
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError:
                # another run's holder() probe holds a shared lock for microseconds: only a
                # lock held through every try is another run's
                if attempt == LOCK_TRIES - 1:
                    holder = _read_fd(fd)
                    for _ in range(25):  # the holder writes its name just after locking
                        if holder:
                            break
                        time.sleep(0.02)
                        holder = _read_fd(fd)
                    os.close(fd)
                    raise CaseError(f"{self.path.parent}: in use by another vpbi run "
                                    f"({holder or 'holder unknown'}); wait for it to finish "
                                    f"or use another --out") from None
                time.sleep(0.02)
        self.stale = _read_fd(fd) or None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()} since "
                      f"{time.strftime('%Y-%m-%dT%H:%M:%S%z')}".encode(), 0)
        self.fd = fd
        return self

    def holder(self) -> str | None:
        """Who holds the lock now ('pid N on HOST since T'), or None if nobody does."""
        import fcntl

        try:
            fd = _open_lock_file(self.path, os.O_RDONLY)
        except (OSError, CaseError):
            return None
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return _read_fd(fd) or "holder unknown"
        finally:
            os.close(fd)  # closing drops a shared lock taken just now
        return None

    def release(self) -> None:
        if self.fd is not None:
            import fcntl

            os.ftruncate(self.fd, 0)
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


def _open_lock_file(path: Path, flags: int) -> int:
    """Open the lock file itself, never through a symlink, and only a regular file (vpbi
    truncates and writes it: it must be vpbi's own)."""
    try:
        fd = os.open(path, flags | os.O_NOFOLLOW, 0o666 & ~_UMASK)
    except OSError:
        if os.path.islink(path):
            raise CaseError(f"{path}: is a symbolic link, not vpbi's lock file; remove it or "
                            f"use another --out") from None
        raise
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise CaseError(f"{path}: is not a regular file, not vpbi's lock file; remove it or "
                        f"use another --out")
    return fd


def _read_fd(fd: int) -> str:
    try:
        return os.pread(fd, 300, 0).decode("utf-8", "replace").strip()
    except OSError:
        return ""


class ResultStore:
    """A results folder that vpbi owns: it writes only into a new or empty folder or one
    holding its own manifest, and removes only the files it writes (by name)."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self.parts = self.root / PARTS

    # -- ownership ---------------------------------------------------------------------
    def state(self) -> str:
        """'absent', 'empty' (nothing but vpbi's lock), 'vpbi' (holds a vpbi manifest),
        'file' (the path is not a folder) or 'foreign' (anything else)."""
        if not self.root.exists() and not self.root.is_symlink():
            return "absent"
        if not self.root.is_dir():
            return "file"
        names = {p.name for p in self.root.iterdir()}
        if names <= {LOCK}:
            return "empty"
        if MANIFEST in names and self._manifest_or_none() is not None:
            return "vpbi"
        return "foreign"

    def _manifest_or_none(self) -> dict | None:
        try:
            man = json.loads(read_small(self.root / MANIFEST))
        except (OSError, ValueError, CaseError):
            return None
        return man if isinstance(man, dict) and man.get("tool") == "vpbi" else None

    def check(self, overwrite: bool, resume: bool, resolved: dict,
              data_files: dict | None = None, locked: bool = False) -> dict | None:
        """Raise CaseError if the folder cannot be used as asked; writes nothing. Returns
        the manifest to continue from when resuming, else None."""
        if resume and overwrite:
            raise CaseError("--resume and --overwrite cannot be used together")
        # a run in progress first (its folder may not look like vpbi's yet); ``locked``:
        # the caller holds the lock itself
        busy = FolderLock(self.root).holder() if self.root.is_dir() and not locked else None
        if busy:
            raise CaseError(f"{self.root}: in use by another vpbi run ({busy}); wait for it "
                            f"to finish or use another --out")
        state = self.state()
        if state == "file":
            raise CaseError(f"{self.root}: exists and is not a folder; choose another --out")
        if state == "foreign":
            what = ("its manifest.json is not a vpbi manifest (unreadable or another tool's)"
                    if (self.root / MANIFEST).exists() else "no vpbi manifest.json")
            raise CaseError(f"{self.root}: folder is not empty and was not made by vpbi "
                            f"({what}); vpbi writes only into a new or empty folder or its "
                            f"own results folder, and never deletes what it did not write: "
                            f"choose another --out")
        if state in ("absent", "empty"):
            return None
        if resume:
            man = self._manifest_or_none()
            if man.get("resolved_case") != json.loads(json.dumps(resolved, default=str)):
                raise CaseError(f"{self.root}: cannot resume: the results were made from "
                                f"a different case (hash {man.get('case_sha256', '?')[:12]}"
                                f"); use --overwrite or another --out")
            old = man.get("data_files", {})
            for path, sha in (data_files or {}).items():
                if old.get(path, sha) != sha:
                    raise CaseError(f"{self.root}: cannot resume: {path} has changed since "
                                    f"the run started (SHA-256 {old[path][:12]} then, "
                                    f"{sha[:12]} now); use --overwrite to start again")
            return man
        if not overwrite:
            raise CaseError(f"{self.root}: results already exist; use --resume to finish "
                            f"an interrupted run, --overwrite to replace them, or --out")
        return None

    def prepare(self, overwrite: bool, resume: bool, resolved: dict,
                data_files: dict | None = None) -> dict:
        """Under the lock: check again (another run may have got there first), clear on
        --overwrite, drop stale temporary files. Returns the manifest to continue from ({}
        if new)."""
        man = self.check(overwrite, resume, resolved, data_files, locked=True)
        if man is not None:
            self.clean_tmp()
            return man
        if self.state() == "vpbi":
            self._clear()  # check() allowed it: --overwrite
        self.root.mkdir(parents=True, exist_ok=True)
        return {}

    def lock(self) -> FolderLock:
        """Make the folder (and its parents); the lock is taken on entering the returned
        context (CaseError if another run holds it)."""
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CaseError(f"{self.root}: cannot make the results folder: "
                            f"{exc.strerror or exc}") from None
        return FolderLock(self.root)

    def _clear(self):
        """Remove vpbi's own files only (by name); other files in the folder stay."""
        # the manifest last: an interrupted clear leaves a folder that is still vpbi's
        self.remove_parts()
        clear_report(self.root / "report")
        self.clean_tmp()
        for name in (SUMMARY, HISTORIES, CASE_TOML, MANIFEST):
            p = self.root / name
            if p.is_file():
                p.unlink()

    def clean_tmp(self) -> None:
        """Temporary files of an interrupted write (vpbi's names: .NAME.XXXX.tmp)."""
        for folder in (self.root, self.parts / "summary", self.parts / "histories"):
            if folder.is_dir():
                for p in folder.glob(".*.tmp"):
                    if p.is_file() and _is_vpbi_tmp(p.name):
                        p.unlink()

    def remove_parts(self) -> None:
        for kind in ("summary", "histories"):
            folder = self.parts / kind
            if not folder.is_dir():
                continue
            for p in folder.iterdir():
                if p.is_file() and (_is_part(p.name) or _is_vpbi_tmp(p.name)):
                    p.unlink()
            _rmdir_if_empty(folder)
        _rmdir_if_empty(self.parts)

    def read_manifest(self) -> dict | None:
        p = self.root / MANIFEST
        if not p.exists():
            return None
        man = self._manifest_or_none()
        if man is None:
            raise CaseError(f"{p}: not a readable vpbi manifest (truncated or edited?)")
        return man

    def write_manifest(self, manifest: dict) -> None:
        atomic_write_bytes(self.root / MANIFEST,
                           json.dumps(manifest, indent=2, default=str).encode())

    def write_case_toml(self, text: str) -> None:
        atomic_write_bytes(self.root / CASE_TOML, text.encode())

    # -- parts -------------------------------------------------------------------------
    def part_path(self, kind: str, batch: int) -> Path:
        return self.parts / kind / f"part-{batch:06d}.parquet"

    def write_part(self, kind: str, batch: int, table: pa.Table) -> None:
        """Atomic: a batch solved twice (a worker lost and its task rerun) replaces its part
        with identical rows, so no row is ever duplicated. A summary part is also kept in
        memory for the merge (_remember_part)."""
        path = self.part_path(kind, batch)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_table(path, table)
        if kind == "summary":
            _remember_part(path, table)

    def batch_complete(self, batch: int, start: int, stop: int, histories: bool,
                       stamp: str) -> bool:
        """True if the batch's parts hold exactly scenarios start..stop-1 of this case: the
        summary part (written last) carries the run's stamp (case and data fingerprint) and
        reads back with those case_ids in order, and the histories part (when asked for)
        carries the stamp and holds those of its rows that are ok. A part that is missing,
        truncated, of another case, or holds another batch's rows is removed, so the batch
        is solved again."""
        s_path, h_path = self.part_path("summary", batch), self.part_path("histories", batch)
        try:
            if _stamp_of(s_path) != stamp:
                raise ValueError("a part of another case")
            t = read_parquet(s_path, columns=["case_id", "status"])
            ids = t.column("case_id").to_pylist()
            if ids != list(range(start, stop)):
                raise ValueError("rows of another batch")
            ok = {c for c, st in zip(ids, t.column("status").to_pylist()) if st == "ok"}
            if histories and ok:
                if _stamp_of(h_path) != stamp:
                    raise ValueError("histories of another case")
                h = read_parquet(h_path, columns=["case_id"]).column("case_id")
                if set(pa.compute.unique(h).to_pylist()) != ok:
                    raise ValueError("histories of other scenarios")
            return True
        except (OSError, ValueError, KeyError, pa.ArrowException):
            for p in (s_path, h_path):
                if p.is_file():
                    p.unlink()
            return False

    def finalize(self, batches: list[int], units: dict, histories: bool,
                 n_scenarios: int) -> dict:
        """Merge the parts into summary.parquet / histories.parquet (streamed; the parts
        stay until the manifest says complete). The summary must hold every scenario once:
        anything else raises IntegrityError and nothing final is replaced. Returns row
        counts."""
        counts = {}
        for kind, name, wanted in (("summary", SUMMARY, True), ("histories", HISTORIES,
                                                                 histories)):
            files = [self.part_path(kind, b) for b in sorted(batches)]
            files = [f for f in files if f.exists()]
            if not wanted or not files:
                continue
            counts[kind] = self._merge(files, self.root / name, units,
                                       n_scenarios if kind == "summary" else None)
        return counts

    def _merge(self, files, target: Path, units: dict, expect_rows: int | None) -> int:
        fd, tmp = _tmp_beside(target)
        os.close(fd)
        rows = 0
        try:
            # union of the parts' columns (a batch whose scenarios all failed may lack some)
            fields = {}
            kept = {f: _kept_part(f) for f in files}
            schemas = [pq.read_schema(f) if kept[f] is None else kept[f].schema for f in files]
            for sch in schemas:
                for fld in sch:
                    if fld.name not in fields or pa.types.is_null(fields[fld.name].type):
                        fields[fld.name] = fld
            schema = pa.schema(list(fields.values()), metadata=schemas[0].metadata)
            writer = pq.ParquetWriter(tmp, schema)
            next_id = 0
            for f in files:
                t = read_parquet(f) if kept[f] is None else kept[f]
                for fld in schema:
                    if fld.name not in t.column_names:
                        t = t.append_column(fld, pa.nulls(t.num_rows, fld.type))
                t = t.select(schema.names).cast(schema)
                if expect_rows is not None:
                    ids = t.column("case_id").to_pylist()
                    if ids != list(range(next_id, next_id + len(ids))):
                        raise IntegrityError(f"{f}: case_id {ids[:1]}... where {next_id} "
                                             f"was expected")
                    next_id += len(ids)
                writer.write_table(t)
                rows += t.num_rows
            writer.close()
            if expect_rows is not None and rows != expect_rows:
                raise IntegrityError(f"{target.name}: {rows} rows merged, the plan has "
                                     f"{expect_rows} scenarios")
            os.replace(tmp, target)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        return rows

    def summary_complete(self, n_scenarios: int) -> bool:
        """summary.parquet holds case_ids 0..n-1 once each, in order."""
        try:
            ids = read_parquet(self.root / SUMMARY, columns=["case_id"]).column("case_id")
            return ids.to_pylist() == list(range(n_scenarios))
        except (OSError, ValueError, KeyError, pa.ArrowException):
            return False


STAMP_KEY = b"vpbi.stamp"


# The summary parts this process wrote, kept for the merge: reading them back took about
# 1.2 ms a part at the end of a run, when nothing else is left to do (issue 14's grid: 10 of
# its 40 ms). A part is taken from here only while its file is the one written (the same
# size, modification and change times and inode): a part rewritten since, by another
# process or a rerun, is read from disk; a kept part is used once. At most
# KEPT_PART_BYTES per process (not counted in a batch's memory, like the road periods of
# core/roughness); the oldest go first.
KEPT_PART_BYTES = 64 * 2**20
_KEPT: OrderedDict = OrderedDict()  # path -> (file identity, table)
_KEPT_LOCK = threading.Lock()


def _file_identity(path: Path) -> tuple:
    st = os.stat(path)
    return st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino


def _remember_part(path: Path, table: pa.Table) -> None:
    with _KEPT_LOCK:
        _KEPT[str(path)] = (_file_identity(path), table)
        _KEPT.move_to_end(str(path))
        while sum(t.nbytes for _, t in _KEPT.values()) > KEPT_PART_BYTES:
            _KEPT.popitem(last=False)


def _kept_part(path: Path) -> pa.Table | None:
    """The table written to path by this process, if path still holds it; forgotten."""
    with _KEPT_LOCK:
        hit = _KEPT.pop(str(path), None)
    try:
        return hit[1] if hit is not None and hit[0] == _file_identity(path) else None
    except OSError:
        return None


def read_parquet(path: Path, columns=None) -> pa.Table:
    """pq.read_table of one Parquet file (a part, a summary), without the dataset layer
    that read_table goes through (about 0.8 ms a call of a run's part checks and merge)."""
    with pq.ParquetFile(path) as pf:
        return pf.read(columns=columns)


def run_stamp(resolved: dict, data_files: dict) -> str:
    """Fingerprint of what a run computes: the resolved case, its data files' hashes and the
    tool version (a resume after an upgrade that changes the numerics must not mix parts)."""
    import hashlib

    from .. import __version__

    text = json.dumps({"case": resolved, "data": data_files, "version": __version__},
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def stamped(table: pa.Table, stamp: str) -> pa.Table:
    meta = dict(table.schema.metadata or {})
    meta[STAMP_KEY] = stamp.encode()
    return table.replace_schema_metadata(meta)


def _stamp_of(path: Path) -> str:
    meta = pq.read_schema(path).metadata or {}
    return meta.get(STAMP_KEY, b"").decode()


class IntegrityError(RuntimeError):
    """The parts on disk do not add up to the plan (not the user's input: exit 3)."""


def _is_part(name: str) -> bool:
    return re.fullmatch(r"part-\d{6,}\.parquet", name) is not None


def _is_vpbi_tmp(name: str) -> bool:
    """Names made by _tmp_beside: '.' + a vpbi file name + '.' + mkstemp's 8 chars + .tmp"""
    return re.fullmatch(r"\.(summary\.parquet|histories\.parquet|manifest\.json|case\.toml|"
                        r"part-\d{6,}\.parquet|[\w.-]+\.(png|csv|json|md|html))\.[\w]{8}"
                        r"\.tmp", name) is not None


def _rmdir_if_empty(folder: Path) -> None:
    try:
        folder.rmdir()
    except OSError:
        pass  # not empty (a file vpbi did not write stays) or gone


REPORT_LISTING = ".vpbi-report.json"


def clear_report(folder: Path) -> None:
    """Remove the files a report listed as its own (REPORT_LISTING); others stay."""
    listing = folder / REPORT_LISTING
    try:
        names = json.loads(read_small(listing)).get("files", [])
    except (OSError, ValueError, CaseError, AttributeError):
        return
    for name in names:
        p = folder / str(name)
        if p.parent == folder and p.is_file():
            p.unlink()
    listing.unlink()
    _rmdir_if_empty(folder)


def read_small(path: Path, limit: int = 64 * 2**20) -> bytes:
    """A vpbi-written file (manifest, listing) of bounded size, regular files only."""
    return read_user_file(path, "file", limit)
