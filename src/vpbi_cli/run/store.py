"""Results folder: Parquet parts per batch, manifest, atomic writes, resume.

results/<study>/
  manifest.json      tool version, case SHA-256, resolved case, grid, timings, batches done
  case.toml          the resolved case (tomli-w), re-runnable as it is
  summary.parquet    one row per scenario (written when the run completes)
  histories.parquet  long format (when output.histories)
  vehicles.parquet   a [stream]'s drawn vehicles, one row each
  parts/summary/part-NNNNNN.parquet, parts/histories/..., parts/vehicles/...
                     one Parquet dataset per table while a run is in progress, each batch
                     written by whichever process solved it (removed at the end)
  .vpbi.lock         the lock a run holds on the folder

vpbi writes only into a new or empty folder (nothing in it but vpbi's own lock and
temporary files) or one holding its own manifest.json, and removes only files it wrote:
its own files by name (the final tables, manifest.json, case.toml, its temporary files),
the parts its manifest lists or that carry its stamp, the report files a report listed,
and never anything through a symbolic link.

Every file is written to a temporary name in the same folder and renamed into place, so a
reader never sees half a file and an interrupted run leaves only whole parts behind. Every
part and final table is recorded in the manifest with its SHA-256, rows and size, and is
written with Parquet page checksums: a part is used (resumed, merged) and a table reported
only while its bytes are the ones recorded, read once, hashed, and parsed from those bytes.
Each run has an id, written into the manifest and into every part it writes: a part of
another run (a worker left over from a killed run) is never merged.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import re
import shutil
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
from .manifest import is_vpbi_manifest, read_manifest

SUMMARY = "summary.parquet"
HISTORIES = "histories.parquet"
VEHICLES = "vehicles.parquet"
# the tables a run writes, by the kind of their parts (parts/<kind>/): the summary, and
# beside it the histories (output.histories) and a stream's drawn vehicles ([stream])
TABLES = {"summary": SUMMARY, "histories": HISTORIES, "vehicles": VEHICLES}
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
    with writing(path):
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


PARQUET_OPTIONS = {"write_page_checksum": True}  # CRC of every page, checked on read


def atomic_write_table(path: Path, table: pa.Table) -> dict:
    """Write ``table`` to ``path`` (temporary file, then rename). Returns its record:
    {"sha256", "rows", "bytes"} of the file as written."""
    sink = pa.BufferOutputStream()  # hashed as written: the file is not read back
    pq.write_table(table, sink, **PARQUET_OPTIONS)
    data = sink.getvalue()
    atomic_write_bytes(path, data)
    return {"sha256": hashlib.sha256(data).hexdigest(), "bytes": data.size,
            "rows": table.num_rows}


def file_digest(path) -> dict:
    """{"sha256", "bytes"} of a file's content (read in 1 MiB pieces)."""
    h, n = hashlib.sha256(), 0
    with open(path, "rb") as fh:
        while chunk := fh.read(2**20):
            h.update(chunk)
            n += len(chunk)
    return {"sha256": h.hexdigest(), "bytes": n}


def read_checked(path: Path, record: dict | None) -> bytes:
    """The bytes of a vpbi-written file (never through a symbolic link), read once; with a
    ``record``, they must be the ones recorded (size and SHA-256), else IntegrityError."""
    return _read_checked(path, record)[0]


def _read_checked(path: Path, record: dict | None) -> tuple[bytes, tuple]:
    """read_checked's bytes, and the identity of the file they were read from."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError as exc:
        if environment_errno(exc) is not None:
            raise  # unreadable here (permissions): the machine's, not a damaged file
        what = "a symbolic link" if os.path.islink(path) else exc.strerror or exc
        raise IntegrityError(f"{path}: cannot be read ({what})") from None
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fh.fileno())
        if not stat.S_ISREG(st.st_mode):
            raise IntegrityError(f"{path}: not a regular file")
        data = fh.read()
    if record is not None:
        if len(data) != record.get("bytes", len(data)):
            raise IntegrityError(f"{path}: {len(data)} bytes, {record['bytes']} recorded "
                                 f"(truncated or replaced)")
        if hashlib.sha256(data).hexdigest() != record.get("sha256"):
            raise IntegrityError(f"{path}: its SHA-256 is not the one recorded when it was "
                                 f"written (the file was changed or damaged)")
    return data, _identity_of(st)


def parquet_from(data: bytes, columns=None) -> pa.Table:
    """A Parquet file's table from its bytes, its page checksums verified."""
    with pq.ParquetFile(pa.BufferReader(data), page_checksum_verification=True) as pf:
        return pf.read(columns=columns)


# errors of the machine, not of vpbi nor of the input: exit code EXIT_ENVIRONMENT (cli.py)
ENVIRONMENT_ERRNOS = {errno.ENOSPC, errno.EFBIG, errno.EACCES, errno.EPERM, errno.EROFS,
                      errno.EDQUOT, errno.EIO, errno.EMFILE, errno.ENFILE}


def environment_errno(exc: BaseException) -> int | None:
    """The errno of an OSError that is the environment's (a full disk, a file-size limit,
    no permission; ENVIRONMENT_ERRNOS), also where pyarrow gives it only in its message
    ('[errno 28] No space left on device'); else None."""
    if not isinstance(exc, OSError):
        return None
    if isinstance(exc, EnvironmentFault):
        return exc.errno
    code = exc.errno
    if code is None:
        m = re.search(r"\[errno (\d+)\]", str(exc), re.IGNORECASE)
        code = int(m.group(1)) if m else None
    return code if code in ENVIRONMENT_ERRNOS else None


class EnvironmentFault(OSError):
    """Something of the machine's that is not a refused write: the results folder moved or
    replaced during the run, a worker process killed (out of memory). Exit 4, as the other
    environment errors, with its own advice (``hint``)."""

    def __init__(self, code: int, message: str, path, hint: str):
        super().__init__(code, message, str(path))
        self.hint = hint


class writing:
    """Context: an OSError of the environment (environment_errno) raised while writing
    ``path`` is raised again as OSError(errno, strerror, path), so that the message can
    name the file (pyarrow's errors name neither the file nor, as an attribute, the
    errno)."""

    def __init__(self, path):
        self.path = path

    def __enter__(self):
        return self

    def __exit__(self, typ, exc, tb):
        code = environment_errno(exc) if exc is not None else None
        if code is None or (getattr(exc, "filename", None) and exc.errno == code):
            return False
        raise OSError(code, os.strerror(code), str(self.path)) from exc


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
    """An exclusive OS lock (flock) on the results folder itself, held while a run uses it,
    with RESULTS/.vpbi.lock naming the holder.

    The lock is on the folder (an open descriptor of it), not on the lock file: deleting
    .vpbi.lock during a run does not let a second run in (a lock on the file would then be
    a lock on a new file). The kernel drops it when the process dies, so a crashed run
    never blocks the next one; the file keeps the holder's pid and start time for the
    message a second run gets, and is emptied on a clean release, so content found on
    taking the lock means the last holder died (a stale lock, reported in ``stale``).
    ``check()`` says whether the folder is still the one locked (not removed or replaced
    during the run)."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self.path = self.root / LOCK
        self.fd = None  # the lock file
        self.dir_fd = None  # the folder, which holds the flock
        self.stale = None

    def acquire(self) -> "FolderLock":
        import fcntl
        import socket

        dir_fd = _lock_target(self.root)
        for attempt in range(LOCK_TRIES):
            try:
                fcntl.flock(dir_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError as exc:
                if exc.errno not in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EACCES):
                    raise
                # another run's holder() probe holds a shared lock for microseconds: only a
                # lock held through every try is another run's
                if attempt == LOCK_TRIES - 1:
                    holder = self._holder_text()
                    for _ in range(25):  # the holder writes its name just after locking
                        if holder:
                            break
                        time.sleep(0.02)
                        holder = self._holder_text()
                    os.close(dir_fd)
                    raise CaseError(f"{self.root}: in use by another vpbi run "
                                    f"({holder or 'holder unknown'}); wait for it to finish "
                                    f"or use another --out") from None
                time.sleep(0.02)
        try:
            fd = _open_lock_file(self.path, os.O_RDWR | os.O_CREAT)
        except BaseException:
            os.close(dir_fd)
            raise
        self.stale = _read_fd(fd) or None
        self.dir_fd, self.fd = dir_fd, fd
        self._identity = _inode(os.stat(self.root))
        with writing(self.path):
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()} since "
                          f"{time.strftime('%Y-%m-%dT%H:%M:%S%z')}".encode(), 0)
        return self

    def _holder_text(self) -> str:
        try:
            fd = _open_lock_file(self.path, os.O_RDONLY)
        except (OSError, CaseError):
            return ""
        try:
            return _read_fd(fd)
        finally:
            os.close(fd)

    def holder(self) -> str | None:
        """Who holds the lock now ('pid N on HOST since T'), or None if nobody does."""
        import fcntl

        try:
            dir_fd = _lock_target(self.root)
        except (OSError, CaseError):
            return None
        try:
            fcntl.flock(dir_fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return self._holder_text() or "holder unknown"
        finally:
            os.close(dir_fd)  # closing drops a shared lock taken just now
        return None

    def check(self) -> None:
        """Raise IntegrityError if the folder locked is no longer at its path (removed or
        replaced while the run used it): what is written next would go elsewhere."""
        if self.dir_fd is None:
            return
        try:
            now = _inode(os.stat(self.root))
        except OSError:
            now = None
        if now != self._identity:
            raise EnvironmentFault(errno.ESTALE, "the results folder was moved, removed or "
                                   "replaced while this run was using it; the run stops",
                                   self.root, "put the folder back, then --resume")

    def release(self) -> None:
        if self.dir_fd is not None:
            import fcntl

            with contextlib.suppress(OSError):
                os.ftruncate(self.fd, 0)
            os.close(self.fd)
            fcntl.flock(self.dir_fd, fcntl.LOCK_UN)
            os.close(self.dir_fd)
            self.fd = self.dir_fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


def _inode(st) -> tuple:
    return st.st_dev, st.st_ino


def _open_folder(root: Path) -> int:
    return os.open(root, os.O_RDONLY | os.O_DIRECTORY)


def _lock_target(root: Path) -> int:
    """The descriptor the run's flock is taken on: the folder itself, where the file system
    can lock a folder (a lock that deleting .vpbi.lock cannot undo), else (NFS emulates
    flock with locks that need a file open for writing) a descriptor of its own of the
    lock file; check() still sees the folder replaced."""
    import fcntl

    fd = _open_folder(root)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return fd
    except OSError as exc:
        if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EACCES):
            return fd  # it can lock: somebody holds it
        os.close(fd)
    return _open_lock_file(Path(root) / LOCK, os.O_RDWR | os.O_CREAT)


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
    holding its own manifest, and removes only the files it wrote (module docstring)."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self.parts = self.root / PARTS
        self._checked: dict = {}  # part path -> identity of the file verify_batch hashed

    # -- ownership ---------------------------------------------------------------------
    def state(self) -> str:
        """'absent', 'empty' (nothing but vpbi's lock and temporary files: a run killed
        before its first manifest was in place), 'vpbi' (holds a vpbi manifest, valid or
        not), 'file' (the path is not a folder) or 'foreign' (anything else)."""
        if not self.root.exists() and not self.root.is_symlink():
            return "absent"
        if not self.root.is_dir():
            return "file"
        names = {p.name for p in self.root.iterdir()}
        if all(n == LOCK or _is_vpbi_tmp(n) for n in names):
            return "empty"
        if MANIFEST in names and is_vpbi_manifest(self.root / MANIFEST):
            return "vpbi"
        return "foreign"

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
            man = self.read_manifest()  # CaseError with the key path if not as written
            if man.get("resolved_case") != json.loads(json.dumps(resolved, default=str)):
                raise CaseError(f"{self.root}: cannot resume: the results were made from "
                                f"a different case (hash {man['case_sha256'][:12]}); use "
                                f"--overwrite or another --out")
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
        --overwrite, drop stale temporary files, make sure no folder vpbi writes into is
        a symbolic link. Returns the manifest to continue from ({} if new)."""
        man = self.check(overwrite, resume, resolved, data_files, locked=True)
        self._refuse_foreign_parts()  # before anything is removed: the folder stays as it is
        if man is None and self.state() == "vpbi":
            self._clear()  # check() allowed it: --overwrite
        self.root.mkdir(parents=True, exist_ok=True)
        self.clean_tmp()
        self._unlink_folder_links()
        return man or {}

    def lock(self) -> FolderLock:
        """Make the folder (and its parents); the lock is taken on entering the returned
        context (CaseError if another run holds it)."""
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            if environment_errno(exc) is not None:
                raise OSError(exc.errno, exc.strerror, str(self.root)) from None
            raise CaseError(f"{self.root}: cannot make the results folder: "
                            f"{exc.strerror or exc}") from None
        return FolderLock(self.root)

    def _folders(self) -> list[Path]:
        return [self.parts] + [self.parts / kind for kind in TABLES] + [self.root / "report"]

    def _unlink_folder_links(self) -> None:
        """A folder vpbi writes into or removes from that is a symbolic link (parts/,
        parts/summary, report/ ...) is removed as a link: what it points to is never
        written into nor deleted from."""
        for folder in self._folders():
            if folder.is_symlink():
                folder.unlink()

    def _refuse_foreign_parts(self) -> None:
        """A file at a part's name that vpbi did not write would be replaced by this run:
        refused (CaseError) rather than replaced. (Behind a link nothing is replaced: the
        link itself is removed.)"""
        if self.parts.is_symlink():
            return
        try:
            man = self.read_manifest() or {}
        except CaseError:
            man = {}
        for kind in TABLES:
            folder = self.parts / kind
            if folder.is_symlink() or not folder.is_dir():
                continue
            for p in folder.iterdir():
                if _is_part(p.name) and not self._is_ours(p, kind, man):
                    raise CaseError(f"{p}: not a part vpbi wrote in this folder (no run of "
                                    f"its manifest wrote it); vpbi does not replace files "
                                    f"it did not write: move it away")

    @staticmethod
    def _is_ours(p: Path, kind: str, man: dict) -> bool:
        """A part file vpbi wrote in this folder: a regular file (not a link) at a part's
        name in vpbi's own parts folder, that the manifest lists (a damaged part may no
        longer read) or that carries vpbi's stamp (a part written but not yet recorded when
        its run was killed, one of an earlier vpbi, or a late one of a killed run's
        worker). A user's file at such a name is neither."""
        try:
            if not stat.S_ISREG(os.lstat(p).st_mode):
                return False
        except OSError:
            return False
        batch = _part_batch(p.name)
        rec = (man.get("parts") or {}).get(str(batch))
        if isinstance(rec, dict) and rec.get(kind) is not None:
            return True
        if batch in (man.get("batches_done") or []):
            return True
        return STAMP_KEY in _meta_of(p)

    def _clear(self):
        """--overwrite: remove vpbi's own files only; other files in the folder stay."""
        try:
            man = self.read_manifest() or {}
        except CaseError:
            man = {}  # not as written: the parts that carry vpbi's stamp are vpbi's
        self._unlink_folder_links()
        # the manifest last: an interrupted clear leaves a folder that is still vpbi's
        self.remove_parts(man)
        clear_report(self.root / "report")
        self.clean_tmp()
        for name in (*TABLES.values(), CASE_TOML, MANIFEST):
            p = self.root / name
            if p.is_symlink() or p.is_file():
                p.unlink()  # a link itself, never what it points to

    def clean_tmp(self) -> None:
        """Temporary files of an interrupted write (vpbi's names: .NAME.XXXX.tmp)."""
        for folder in (self.root, *(self.parts / kind for kind in TABLES)):
            if folder.is_dir() and not folder.is_symlink() and not self.parts.is_symlink():
                for p in folder.glob(".*.tmp"):
                    if _is_vpbi_tmp(p.name) and p.is_file() and not p.is_symlink():
                        p.unlink()

    def remove_parts(self, man: dict | None = None) -> None:
        """Remove the parts this folder's runs wrote (_is_ours) and the part folders if
        that leaves them empty; never through a symbolic link."""
        if man is None:
            try:
                man = self.read_manifest() or {}
            except CaseError:
                man = {}
        if self.parts.is_symlink():
            return
        for kind in TABLES:
            folder = self.parts / kind
            if folder.is_symlink() or not folder.is_dir():
                continue
            for p in folder.iterdir():
                if (_is_part(p.name) and self._is_ours(p, kind, man)) or (
                        _is_vpbi_tmp(p.name) and p.is_file() and not p.is_symlink()):
                    p.unlink()
            _rmdir_if_empty(folder)
        _rmdir_if_empty(self.parts)

    def read_manifest(self) -> dict | None:
        """The manifest as a dict, validated (run/manifest.py: CaseError naming the key
        where it is not as vpbi writes it); None where there is none."""
        p = self.root / MANIFEST
        if not p.exists() and not p.is_symlink():
            return None
        return read_manifest(p).model_dump(exclude_none=False)

    def write_manifest(self, manifest: dict, lock: "FolderLock | None" = None) -> None:
        """Written after every batch: compact while the run goes on (json's C encoder; an
        indented dump is pure Python, slow on the manifest of a long run), indented once it
        is complete."""
        if lock is not None:
            lock.check()
        text = (json.dumps(manifest, indent=1, default=str)
                if manifest.get("status") == "complete" else
                json.dumps(manifest, separators=(",", ":"), default=str))
        atomic_write_bytes(self.root / MANIFEST, text.encode())

    def write_case_toml(self, text: str) -> None:
        atomic_write_bytes(self.root / CASE_TOML, text.encode("utf-8"))

    # -- parts -------------------------------------------------------------------------
    def part_path(self, kind: str, batch: int) -> Path:
        return self.parts / kind / f"part-{batch:06d}.parquet"

    def write_part(self, kind: str, batch: int, table: pa.Table, keep: bool = True) -> dict:
        """Atomic: a batch solved twice (a worker lost and its task rerun) replaces its part
        with identical rows, so no row is ever duplicated. Returns the part's record
        {"sha256", "rows", "bytes"}. A summary part is also kept in memory for the merge
        (_remember_part), where ``keep``: by the process that merges."""
        path = self.part_path(kind, batch)
        for folder in (self.parts, path.parent):
            if folder.is_symlink():
                raise EnvironmentFault(errno.ESTALE, "a symbolic link appeared where vpbi "
                                       "writes its parts; the run stops", folder,
                                       "remove the link, then --resume")
        with writing(path.parent):
            path.parent.mkdir(parents=True, exist_ok=True)
        record = atomic_write_table(path, table)
        if kind == "summary" and keep:
            _remember_part(path, table, record["sha256"])
        return record

    def verify_batch(self, batch: int, start: int, stop: int, extra: tuple, stamp: str,
                     record: dict | None, runs) -> dict | None:
        """The batch's parts if they hold exactly scenarios start..stop-1 of this case, as
        ``record`` lists them ({"run", "summary", and the ``extra`` kinds: "histories",
        "vehicles"}: SHA-256, rows, size), written by one of ``runs`` with the run's
        ``stamp`` (case and data fingerprint): the record, else None. Histories are those of
        the scenarios that are ok, a stream's vehicles those of every scenario. The bytes
        are read once, hashed and parsed from those bytes. A part that is missing, damaged,
        of another run or case, or holds other rows is removed (it is vpbi's: at a part's
        name in vpbi's own parts folder), so the batch is solved again."""
        s_path = self.part_path("summary", batch)
        paths = [s_path] + [self.part_path(kind, batch) for kind in extra]
        try:
            if not isinstance(record, dict) or record.get("run") not in runs:
                raise IntegrityError("no record of this folder's runs")
            if self.parts.is_symlink() or s_path.parent.is_symlink():
                raise IntegrityError("parts behind a symbolic link")
            s = _table_checked(s_path, record.get("summary"), ["case_id", "status"], stamp,
                               record["run"], self._checked)
            ids = s.column("case_id").to_pylist()
            if ids != list(range(start, stop)):
                raise IntegrityError("rows of another batch")
            ok = {c for c, st in zip(ids, s.column("status").to_pylist()) if st == "ok"}
            owners = {"histories": ok, "vehicles": set(ids)}  # whose rows each part holds
            for kind in extra:
                if not owners[kind]:
                    continue
                t = _table_checked(self.part_path(kind, batch), record.get(kind),
                                   ["case_id"], stamp, record["run"], self._checked)
                if set(pa.compute.unique(t.column("case_id")).to_pylist()) != owners[kind]:
                    raise IntegrityError(f"{kind} of other scenarios")
            return record
        except (OSError, ValueError, KeyError, TypeError, IntegrityError, pa.ArrowException):
            for p in paths:
                if not self.parts.is_symlink() and p.is_file() and not p.is_symlink():
                    p.unlink()
            return None

    def finalize(self, parts: dict, units: dict, extra: tuple, n_scenarios: int) -> dict:
        """Merge the parts (``parts``: batch -> record, every batch of the plan) into
        summary.parquet and the ``extra`` tables (histories.parquet, vehicles.parquet),
        streamed a part at a time (the parts stay
        until the manifest says complete). A part is used only while its bytes are the
        recorded ones (else BadPart, naming the batches, to be solved again: bad_parts
        checks them all first); the summary must hold every scenario once (else
        IntegrityError); nothing final is replaced then. Checks the free space first.
        Returns {table name: record}."""
        order = sorted(parts)
        kinds = [(kind, TABLES[kind]) for kind in ("summary", *extra)]
        jobs = []
        for kind, name in kinds:
            files = [(b, self.part_path(kind, b), parts[b].get(kind)) for b in order]
            files = [f for f in files if f[2] is not None]
            if files:
                jobs.append((kind, name, files))
        self._check_space({kind: [rec for _, _, rec in files] for kind, _, files in jobs})
        return {name: self._merge(files, self.root / name, units,
                                  n_scenarios if kind == "summary" else None)
                for kind, name, files in jobs}

    def bad_parts(self, parts: dict, extra: tuple) -> list[int]:
        """The batches whose parts are not (any longer) the bytes recorded: a part still
        the file verify_batch hashed (the same identity), else its size and SHA-256
        (streamed)."""
        bad = []
        for b in sorted(parts):
            for kind in ("summary", *extra):
                rec = parts[b].get(kind)
                if rec is None:
                    continue
                path = self.part_path(kind, b)
                try:
                    if self._checked.get(str(path)) == _file_identity(path):
                        continue
                except OSError:
                    pass
                try:
                    _digest_matches(path, rec)
                except IntegrityError:
                    bad.append(b)
                    break
        return bad

    def _check_space(self, records: dict) -> None:
        """The merge writes the final tables beside the parts, which stay until the merged
        tables are in place: it needs about as much free space as the parts hold (ENOSPC
        before any byte is written), and a file-size limit above the largest table
        (EFBIG)."""
        import resource

        sizes = [sum(r["bytes"] for r in recs) for recs in records.values()]
        need = sum(sizes) + 2**20
        free = shutil.disk_usage(self.root).free
        if free < need:
            raise OSError(errno.ENOSPC, f"{os.strerror(errno.ENOSPC)}: the final merge needs "
                          f"about {need / 2**20:,.1f} MiB, {free / 2**20:,.1f} MiB are free",
                          str(self.root))
        soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
        largest = max(sizes, default=0)
        if soft != resource.RLIM_INFINITY and soft < largest:
            raise OSError(errno.EFBIG, f"{os.strerror(errno.EFBIG)}: a final table may take "
                          f"up to {largest / 2**20:,.1f} MiB, over the file-size limit "
                          f"(ulimit -f) of {soft / 2**20:,.1f} MiB", str(self.root))

    def _merge(self, files, target: Path, units: dict, expect_rows: int | None) -> dict:
        """files: (batch, path, record) in batch order. The union of the parts' columns
        from their footers first (a batch whose scenarios all failed may lack some), then
        each part read, checked against its record and written, one at a time."""
        fd, tmp = _tmp_beside(target)
        os.close(fd)
        rows = 0
        try:
            with writing(target):
                fields, meta = {}, None
                for b, f, rec in files:
                    sch = self._part_schema(b, f, rec)
                    meta = sch.metadata if meta is None else meta
                    for fld in sch:
                        if fld.name not in fields or pa.types.is_null(fields[fld.name].type):
                            fields[fld.name] = fld
                meta = {k: v for k, v in (meta or {}).items() if k not in (STAMP_KEY, RUN_KEY)}
                schema = pa.schema(list(fields.values()), metadata=meta)
                writer = pq.ParquetWriter(tmp, schema, **PARQUET_OPTIONS)
                next_id = 0
                for b, f, rec in files:
                    t = self._part_table(b, f, rec)
                    for fld in schema:
                        if fld.name not in t.column_names:
                            t = t.append_column(fld, pa.nulls(t.num_rows, fld.type))
                    try:
                        t = t.select(schema.names).cast(schema)
                    except (ValueError, KeyError, pa.ArrowException) as exc:
                        raise BadPart([b], f"{f}: {exc}") from None
                    if expect_rows is not None:
                        ids = t.column("case_id").to_pylist()
                        if ids != list(range(next_id, next_id + len(ids))):
                            raise IntegrityError(f"{f}: case_id {ids[:1]}... where "
                                                 f"{next_id} was expected")
                        next_id += len(ids)
                    writer.write_table(t)
                    rows += t.num_rows
                    del t
                writer.close()
                if expect_rows is not None and rows != expect_rows:
                    raise IntegrityError(f"{target.name}: {rows} rows merged, the plan has "
                                         f"{expect_rows} scenarios")
                record = {**file_digest(tmp), "rows": rows}
                os.replace(tmp, target)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        return record

    def _part_schema(self, batch: int, path: Path, record: dict) -> pa.Schema:
        kept = _kept_part(path, record["sha256"], take=False)
        if kept is not None:
            return kept.schema
        try:
            if os.path.islink(path):
                raise IntegrityError(f"{path}: a symbolic link")
            return pq.read_schema(path)
        except (IntegrityError, OSError, pa.ArrowException) as exc:
            raise BadPart([batch], f"{exc}") from None

    def _part_table(self, batch: int, path: Path, record: dict) -> pa.Table:
        """A part for the merge: the table this process wrote there while the file is
        still that one, else its bytes, which must be the recorded ones (BadPart)."""
        kept = _kept_part(path, record["sha256"])
        if kept is not None:
            return kept
        try:
            return parquet_from(read_checked(path, record))
        except (IntegrityError, pa.ArrowException) as exc:
            raise BadPart([batch], f"{exc}") from None

    def legacy_complete(self, n_scenarios: int, histories: bool) -> bool:
        """A complete folder of a vpbi that recorded no checksums: complete while its
        summary holds case_id 0..n-1 once each and its histories table reads (as that vpbi
        checked); else it is solved again."""
        try:
            ids = parquet_from(read_checked(self.root / SUMMARY, None), ["case_id"])
            if ids.column("case_id").to_pylist() != list(range(n_scenarios)):
                return False
            if histories:
                with pq.ParquetFile(self.root / HISTORIES) as pf:
                    pf.metadata  # noqa: B018 (the footer reads)
            return True
        except (OSError, ValueError, KeyError, IntegrityError, pa.ArrowException):
            return False

    def verify_tables(self, man: dict) -> list[str]:
        """The problems of the final tables against the manifest's records (missing,
        another size or SHA-256); [] when they are as written."""
        problems = []
        tables = man.get("tables") or {}
        wanted = [SUMMARY] + [t for t in (HISTORIES, VEHICLES) if t in tables]
        for name in wanted:
            if name not in tables:
                problems.append(f"{self.root / name}: not recorded in the manifest")
                continue
            try:
                _digest_matches(self.root / name, tables[name])
            except IntegrityError as exc:
                problems.append(str(exc))
        return problems


def _digest_matches(path: Path, rec: dict) -> None:
    """IntegrityError unless the file's size and SHA-256 are the recorded ones (streamed:
    a histories table may be larger than memory)."""
    try:
        if os.path.islink(path):
            raise IntegrityError(f"{path}: a symbolic link, not the file vpbi wrote")
        got = file_digest(path)
    except OSError as exc:
        if environment_errno(exc) is not None:
            raise  # unreadable here (permissions): the machine's, not a damaged file
        raise IntegrityError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if got["bytes"] != rec["bytes"]:
        raise IntegrityError(f"{path}: {got['bytes']} bytes, {rec['bytes']} recorded "
                             f"(truncated or replaced)")
    if got["sha256"] != rec["sha256"]:
        raise IntegrityError(f"{path}: its SHA-256 is not the one recorded when it was "
                             f"written (the file was changed or damaged)")


def _table_checked(path: Path, record: dict | None, columns, stamp: str, run: str,
                   checked: dict):
    if record is None:
        raise IntegrityError(f"{path}: no record")
    data, identity = _read_checked(path, record)
    t = parquet_from(data, columns)
    meta = t.schema.metadata or {}
    if meta.get(STAMP_KEY, b"").decode() != stamp:
        raise IntegrityError(f"{path}: a part of another case")
    if meta.get(RUN_KEY, b"").decode() != run:
        raise IntegrityError(f"{path}: a part of another run")
    if t.num_rows != record.get("rows"):
        raise IntegrityError(f"{path}: rows not as recorded")
    checked[str(path)] = identity
    return t


class BadPart(RuntimeError):
    """Parts that are not as recorded when the merge comes to them: their batches are
    solved again."""

    def __init__(self, batches: list, why: str):
        super().__init__(f"batches {batches}: {why}")
        self.batches = list(batches)


STAMP_KEY = b"vpbi.stamp"  # the run's case and data fingerprint (run_stamp)
RUN_KEY = b"vpbi.run"  # the id of the run that wrote a part


# The summary parts this process wrote, kept for the merge: reading them back costs time at
# the end of a run, when nothing else is left to do. A part is taken from here only while its file is the one written (the same
# size, modification and change times and inode) and its record's SHA-256 is the one it
# was written with: a part rewritten since, by another process or a rerun, is read from
# disk and checked against its record; a kept part is used once. At most KEPT_PART_BYTES
# per process (not counted in a batch's memory, like the road periods of core/roughness);
# the oldest go first.
KEPT_PART_BYTES = 64 * 2**20
_KEPT: OrderedDict = OrderedDict()  # path -> (file identity, SHA-256, table)
_KEPT_LOCK = threading.Lock()


def _file_identity(path: Path) -> tuple:
    return _identity_of(os.lstat(path))


def _identity_of(st) -> tuple:
    """A file as it is on disk: a rename onto it or a write into it changes one of these
    (the change time cannot be set back by a user)."""
    return st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino, st.st_mode


def _remember_part(path: Path, table: pa.Table, sha256: str = "") -> None:
    with _KEPT_LOCK:
        _KEPT[str(path)] = (_file_identity(path), sha256, table)
        _KEPT.move_to_end(str(path))
        while sum(t.nbytes for _, _, t in _KEPT.values()) > KEPT_PART_BYTES:
            _KEPT.popitem(last=False)


def _kept_part(path: Path, sha256: str = "", take: bool = True) -> pa.Table | None:
    """The table written to path by this process, if path still holds it and it was
    written with content ``sha256``; forgotten once taken (``take``)."""
    with _KEPT_LOCK:
        hit = _KEPT.pop(str(path), None) if take else _KEPT.get(str(path))
    try:
        return (hit[2] if hit is not None and hit[0] == _file_identity(path)
                and hit[1] == sha256 else None)
    except OSError:
        return None


def read_parquet(path: Path, columns=None) -> pa.Table:
    """pq.read_table of one Parquet file (a part, a summary), without the dataset layer
    that read_table goes through (a share of every part check and of the merge);
    page checksums are verified where the file has them."""
    with pq.ParquetFile(path, page_checksum_verification=True) as pf:
        return pf.read(columns=columns)


def run_stamp(resolved: dict, data_files: dict) -> str:
    """Fingerprint of what a run computes: the resolved case, its data files' hashes and the
    tool version (a resume after an upgrade that changes the numerics must not mix parts)."""
    from .. import __version__

    text = json.dumps({"case": resolved, "data": data_files, "version": __version__},
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def stamped(table: pa.Table, stamp: str, run: str = "") -> pa.Table:
    """The table with the run's stamp and id in its schema metadata (a part)."""
    meta = dict(table.schema.metadata or {})
    meta[STAMP_KEY] = stamp.encode()
    meta[RUN_KEY] = run.encode()
    return table.replace_schema_metadata(meta)


def _meta_of(path: Path) -> dict:
    """A Parquet file's schema metadata (a link or a file that does not read: {})."""
    try:
        if os.path.islink(path):
            return {}
        return pq.read_schema(path).metadata or {}
    except (OSError, ValueError, pa.ArrowException):
        return {}


class IntegrityError(RuntimeError):
    """The parts on disk do not add up to the plan, or a file is not as recorded."""


def _is_part(name: str) -> bool:
    return re.fullmatch(r"part-\d{6,}\.parquet", name) is not None


def _part_batch(name: str) -> int:
    return int(name[len("part-"):-len(".parquet")])


def _is_vpbi_tmp(name: str) -> bool:
    """Names made by _tmp_beside: '.' + a vpbi file name + '.' + mkstemp's 8 chars + .tmp"""
    return re.fullmatch(r"\.(summary\.parquet|histories\.parquet|vehicles\.parquet|"
                        r"manifest\.json|case\.toml|part-\d{6,}\.parquet|"
                        r"[\w.-]+\.(png|csv|json|md|html))\.[\w]{8}\.tmp", name) is not None


def _rmdir_if_empty(folder: Path) -> None:
    try:
        folder.rmdir()
    except OSError:
        pass  # not empty (a file vpbi did not write stays) or gone


REPORT_LISTING = ".vpbi-report.json"


def clear_report(folder: Path) -> None:
    """Remove the files a report listed as its own (REPORT_LISTING); others stay. Never
    through a symbolic link (a linked report folder is another folder: untouched)."""
    if folder.is_symlink() or not folder.is_dir():
        return
    listing = folder / REPORT_LISTING
    try:
        names = json.loads(read_small(listing)).get("files", [])
    except (OSError, ValueError, CaseError, AttributeError, RecursionError):
        return
    if not isinstance(names, list):
        return
    for name in names:
        p = folder / str(name)
        if p.parent == folder and p.is_file() and not p.is_symlink():
            p.unlink()
    listing.unlink()
    _rmdir_if_empty(folder)


def read_small(path: Path, limit: int = 64 * 2**20) -> bytes:
    """A vpbi-written file (manifest, listing) of bounded size, regular files only."""
    return read_user_file(path, "file", limit)


def checked_results(root: Path, histories: bool, force: bool = False):
    """A finished results folder, for reading (vpbi report): (manifest, the bytes of
    summary.parquet, warnings). The manifest must be valid (run/manifest.py) and say the
    run is complete, and each table read must be the one it recorded (size, SHA-256, rows;
    the summary's case_ids 0..n-1 once each): else CaseError naming the file, or with
    ``force`` the same as warnings (an invalid manifest is then ignored). A folder of an
    earlier vpbi, whose manifest records no checksums, is checked by its rows alone."""
    root = Path(root)
    problems, man = [], {}
    try:
        man = ResultStore(root).read_manifest()
        if man is None:
            man = {}
            problems.append(f"{root / MANIFEST}: missing, so the tables cannot be checked "
                            f"against what the run wrote")
    except CaseError as exc:
        if not force:
            raise
        problems.append(f"{exc} (ignored with --force)")
        man = {}
    if man and man.get("status") != "complete":
        problems.append(f"{root / MANIFEST}: the run is not complete (status "
                        f"{man.get('status')!r}); finish it with vpbi run ... --resume")
    summary = root / SUMMARY
    rec = (man.get("tables") or {}).get(SUMMARY)
    try:
        data = read_checked(summary, rec)
    except IntegrityError as exc:
        if not force or not summary.is_file() or summary.is_symlink():
            raise CaseError(_refusal([str(exc)] + problems, force)) from None
        problems.append(str(exc))
        data = read_checked(summary, None)
    problems += _row_problems(summary, data, man)
    if histories and rec is not None:
        h_rec = (man.get("tables") or {}).get(HISTORIES)
        if h_rec is not None and (root / HISTORIES).exists():  # (a missing one: report's)
            try:
                _digest_matches(root / HISTORIES, h_rec)
            except IntegrityError as exc:
                problems.append(str(exc))
    if problems and not force:
        raise CaseError(_refusal(problems, force))
    return man, data, problems


def _row_problems(path: Path, data: bytes, man: dict) -> list[str]:
    """The summary's rows against the manifest: case_ids 0..n-1, each once."""
    try:
        ids = parquet_from(data, ["case_id"]).column("case_id").to_pylist()
    except (OSError, KeyError, ValueError, pa.ArrowException) as exc:
        return [f"{path}: not a readable vpbi summary ({exc})"]
    n = (man.get("grid") or {}).get("scenarios", len(ids))
    if len(ids) != n or ids != list(range(n)):
        dup = len(ids) - len(set(ids))
        return [f"{path}: {len(ids)} rows" + (f" ({dup} repeated)" if dup else "")
                + f" where the run has {n} scenarios with case_id 0 to {n - 1} once each"]
    return []


def _refusal(problems: list[str], force: bool) -> str:
    return "\n".join(problems[:20] + ([] if force else [
        "the results are not as the run wrote them: run the study again (--resume rebuilds "
        "what it can, --overwrite starts again), or report anyway with --force"]))
