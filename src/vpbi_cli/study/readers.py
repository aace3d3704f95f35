"""Data files a case reads: road profile CSVs (x [m], elevation [m], up +), the modes file
and static influence lines of a bridge from a modes file (bridge.model = "modal"), and the
SHA-256 of every data file, recorded so that a resume with changed file content is
refused.

Every data file is read through ``data_bytes``: its bytes are read once, hashed, and what
is parsed from them is cached by that hash ("hash what you load, load what you hashed").
A process pins the content it uses of each file (the first read pins it; a batch task pins
what its run started with): a later read that finds other content is refused, so a run
never mixes two versions of a file, whatever any cache holds."""

from __future__ import annotations

import hashlib
import os
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np

from ..core.roughness import Profile
from .grid import FILE_AXES
from .schema import Case, CaseError, read_user_file

# ------------------------------------------------------------ data file content

_PINNED: dict[str, str] = {}  # absolute path -> SHA-256 of the content this process uses
_CONTENT: OrderedDict = OrderedDict()  # SHA-256 -> bytes, of pinned files, oldest first
_PARSED: OrderedDict = OrderedDict()  # (kind, SHA-256, ...) -> what was parsed from them
_DATA_LOCK = threading.Lock()  # two batches in flight read on two threads
CONTENT_BYTES = 256 * 2**20  # bytes of file content kept per process (then read again)
PARSED_ITEMS = 32


class DataFileChanged(CaseError):
    """A data file no longer holds the content its run started with: the run stops (exit 2);
    never a failed scenario, whose row would then stand in a finished folder."""


def changed_message(path, then: str, now: str) -> str:
    return (f"{path}: changed while the run was using it (SHA-256 {then[:12]} at the "
            f"start, {now[:12]} now); the batches solved so far are kept: restore the file "
            f"and --resume, or --overwrite")


_WATCH = threading.local()  # .found: the changes a batch on this thread has met


def watch_changes() -> None:
    """From now on this thread's reads note a pinned file found changed (a batch, before
    it solves: see changes_seen)."""
    _WATCH.found = []


def changes_seen() -> list[str]:
    """What this thread's reads found changed since watch_changes (a batch checks it before
    writing its parts: an error a model wrapped into a failed scenario must still stop the
    run)."""
    return list(getattr(_WATCH, "found", []))


def _key(path) -> str:
    """A data file's key: its absolute path as the case names it, links not resolved (a
    link repointed during a run is then a changed file, not another file)."""
    return os.path.abspath(path)


def new_snapshot() -> None:
    """Forget what this process pinned: the next read of each file pins its content (a
    new plan)."""
    with _DATA_LOCK:
        _PINNED.clear()
        _CONTENT.clear()
        _PARSED.clear()


def pin(pins: dict) -> None:
    """Pin ``pins`` ({path: SHA-256}: what a run started with) in this process: a batch
    solved here then uses that content or stops (data_bytes). Caches stay: they are keyed
    by content."""
    with _DATA_LOCK:
        for path, sha in pins.items():
            _PINNED[_key(path)] = sha


def data_bytes(path: Path, what: str, limit: int, where: str = "") -> tuple[bytes, str]:
    """(bytes, SHA-256) of a data file, the content this process has pinned for it; the
    first read pins it. A file whose content is no longer the pinned one is refused
    (DataFileChanged): the run that pinned it must not take the new content for part of
    its work."""
    key = _key(path)
    with _DATA_LOCK:
        sha = _PINNED.get(key)
        data = _CONTENT.get(sha) if sha is not None else None
        if data is not None:
            _CONTENT.move_to_end(sha)
            return data, sha
    data = read_user_file(Path(path), what, limit, where)
    now = hashlib.sha256(data).hexdigest()
    with _DATA_LOCK:
        sha = _PINNED.setdefault(key, now)  # (another thread may have pinned it meanwhile)
        if sha == now:
            _CONTENT[now] = data
            while len(_CONTENT) > 1 and sum(map(len, _CONTENT.values())) > CONTENT_BYTES:
                _CONTENT.popitem(last=False)
            return data, now
    message = changed_message(path, sha, now)
    if hasattr(_WATCH, "found"):
        _WATCH.found.append(message)
    raise DataFileChanged(message)


def parsed(key: tuple, sha: str, parse: Callable[[], object]):
    """``parse()``, cached by (key, the content's SHA-256): a file parsed once per content,
    never by its name or modification time."""
    k = (*key, sha)
    with _DATA_LOCK:
        if k in _PARSED:
            _PARSED.move_to_end(k)
            return _PARSED[k]
    value = parse()
    with _DATA_LOCK:
        _PARSED[k] = value
        while len(_PARSED) > PARSED_ITEMS:
            _PARSED.popitem(last=False)
    return value


def _cached_profile(case: Case, base_dir: Path) -> Profile | None:
    pf = case.roughness.profile_file
    if pf is None:
        return None
    p = (base_dir / pf) if not Path(pf).is_absolute() else Path(pf)
    try:
        return load_profile_file(p)
    except (CaseError, OSError):
        return None  # reported by _check_profile_file


def _check_profile_file(case: Case, base_dir: Path, file: str):
    pf = case.roughness.profile_file
    if pf is None:
        return
    p = (base_dir / pf) if not Path(pf).is_absolute() else Path(pf)
    load_profile_file(p, file)  # not found, not a regular file, unreadable: CaseError


MAX_PROFILE_BYTES = 512 * 2**20


MAX_PROFILE_ELEVATION = 10.0  # m: a road profile, not a terrain


PLAUSIBLE_PROFILE_ELEVATION = 0.1  # m: above it, most likely millimetres read as metres


def load_profile_file(p: Path, file: str = "") -> Profile:
    """The road of a profile file (the content this process pinned for it: data_bytes),
    parsed once per content."""
    where = f"{file}: roughness.profile_file" if file else ""
    data, sha = data_bytes(p, "profile file", MAX_PROFILE_BYTES, where)
    return parsed(("profile", str(p), file), sha, lambda: _parse_profile(data, p, file))


def _parse_profile(raw: bytes, p: Path, file: str) -> Profile:
    try:
        lines = raw.decode("utf-8").splitlines()
    except UnicodeDecodeError:
        raise CaseError(f"{file}: roughness.profile_file: {p}: not a UTF-8 text file") from None
    try:
        data = np.loadtxt(lines, delimiter=",", comments="#", ndmin=2)
    except ValueError:
        try:
            data = np.loadtxt(lines, delimiter=",", comments="#", ndmin=2, skiprows=1)
        except ValueError as exc:
            raise CaseError(f"{file}: roughness.profile_file: {p}: expected two numeric CSV "
                            f"columns x [m], elevation [m] ({exc})") from None
    if data.shape[1] != 2 or data.shape[0] < 2:
        raise CaseError(f"{file}: roughness.profile_file: {p}: expected two CSV columns "
                        f"x [m], elevation [m] and at least two rows")
    if np.abs(data[:, 1]).max(initial=0.0) > MAX_PROFILE_ELEVATION:
        raise CaseError(f"{file}: roughness.profile_file: {p}: elevations up to "
                        f"{np.abs(data[:, 1]).max():.3g} m; allowed: at most "
                        f"{MAX_PROFILE_ELEVATION:g} m (the column is metres, up +)")
    try:
        return Profile(data[:, 0], data[:, 1])
    except ValueError as exc:
        raise CaseError(f"{file}: roughness.profile_file: {p}: {exc}") from None


def data_file_paths(case: Case, base_dir: Path) -> list[Path]:
    """The absolute paths of the data files a case reads (profile, DMA, modes and influence
    lines, an OpenSees script), those of a data-file sweep axis too."""
    paths = []
    if case.roughness.profile_file is not None:
        paths.append(case.roughness.profile_file)
    paths += [f for f in (getattr(case.bridge, name.split(".")[1], None)
                          for name in FILE_AXES) if f]
    paths += [f for name in FILE_AXES for f in (case.sweep.get(name) or [])
              if isinstance(f, str) and f]
    if case.pavement.material is not None:
        paths += [L.dma_file for L in case.pavement.material.layers if L.dma_file]
    return [Path(_absolute(p, base_dir)) for p in paths]


def data_file_hashes(case: Case, base_dir: Path) -> dict:
    """{absolute path: SHA-256} of the data files a case reads, the content this process
    uses (data_bytes): recorded in the manifest so that a resume with changed file content
    is refused."""
    return {str(full): data_bytes(full, "data file", MAX_PROFILE_BYTES)[1]
            for full in data_file_paths(case, base_dir)}


def file_sha256(path: Path) -> str:
    """SHA-256 of a data file's bytes as they are on disk now (a run checks before each
    batch that its files still hold what it started with, to stop early and say so). The
    hash is worked out again whenever the file's size, modification or change time or
    inode differ: the change time cannot be set back by a user (touch sets only the
    others), so an edit is never missed. What a run loads comes from data_bytes."""
    try:
        st = os.stat(path)
    except OSError:
        return _sha256_of(str(path), None)  # read_user_file reports why
    return _sha256_of(str(path), (st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino))


_HASHED: OrderedDict = OrderedDict()  # (path, stat identity) -> SHA-256


def _sha256_of(path: str, identity) -> str:
    key = (path, identity)
    with _DATA_LOCK:
        if identity is not None and key in _HASHED:
            _HASHED.move_to_end(key)
            return _HASHED[key]
    sha = hashlib.sha256(read_user_file(Path(path), "data file",
                                        MAX_PROFILE_BYTES)).hexdigest()
    with _DATA_LOCK:
        _HASHED[key] = sha
        while len(_HASHED) > 32:
            _HASHED.popitem(last=False)
    return sha


def _absolute(path: str, base_dir: Path) -> str:
    """The absolute path of a case's data file, links not resolved (data_bytes' key)."""
    p = Path(path)
    return os.path.abspath(p if p.is_absolute() else base_dir / p)


# ------------------------------------------------------------ bridges from a modes file

MAX_MODES_FILE_BYTES = 256 * 2**20
MIN_SAMPLES = 4  # a not-a-knot cubic spline needs four


def _case_path(path: str, base_dir: Path) -> Path:
    p = Path(path)
    return p if p.is_absolute() else base_dir / p


def _cell(row: int, col: int, names: list, lines: list) -> str:
    """'row 3 (line 4), column 2 (mode1)': a data row (0-based row, col) as a user finds it."""
    return f"row {row + 1} (line {lines[row]}), column {col + 1} ({names[col]})"


class Table(NamedTuple):
    """A numeric CSV: column names, values (rows, columns), the file line of each row and
    of the header."""

    names: list
    values: np.ndarray
    lines: list
    header_line: int


def read_table(path: Path, what: str, where: str) -> Table:
    """A numeric CSV with a header whose first column is x: comma-separated, blank lines and lines starting with #
    skipped. Every cell must be a finite number; errors name ``where`` (the case file and
    key), the file, the row and the column (CaseError). Parsed once per file content."""
    try:
        data, sha = data_bytes(path, what, MAX_MODES_FILE_BYTES)
        return parsed(("table", str(path), what), sha, lambda: _table(str(path), what, data))
    except CaseError as exc:
        raise type(exc)(f"{where}: {exc}") from None


def _table(path: str, what: str, data: bytes) -> Table:
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise CaseError(f"{path}: not a UTF-8 text file") from None
    rows = [(k, line) for k, line in enumerate(text.splitlines(), start=1)
            if line.strip() and not line.lstrip().startswith("#")]
    if not rows:
        raise CaseError(f"{path}: {what} is empty; expected a header (x, ...) and rows")
    head_line, head = rows[0]
    names = [n.strip() for n in head.split(",")]
    if len(names) < 2 or names[0].lower() != "x" or not all(names):
        raise CaseError(f"{path}: line {head_line} (the header): expected column names "
                        f"x, then one per column of values (got {head.strip()[:80]!r})")
    lines, values = [], []
    for k, line in rows[1:]:
        cells = line.split(",")
        r = len(values)
        if len(cells) != len(names):
            raise CaseError(f"{path}: row {r + 1} (line {k}): {len(cells)} values; the "
                            f"header has {len(names)} columns")
        lines.append(k)
        values.append([_number(c, r, j, names, lines, path) for j, c in enumerate(cells)])
    if len(values) < MIN_SAMPLES:
        raise CaseError(f"{path}: {len(values)} rows of values; at least {MIN_SAMPLES} "
                        f"needed (the shapes are cubic splines through the rows)")
    return Table(names, np.array(values), lines, head_line)


def _number(cell: str, row: int, col: int, names: list, lines: list, path: str) -> float:
    try:
        v = float(cell)
    except ValueError:
        raise CaseError(f"{path}: {_cell(row, col, names, lines)}: {cell.strip()[:40]!r} is "
                        f"not a number") from None
    if not np.isfinite(v):
        raise CaseError(f"{path}: {_cell(row, col, names, lines)}: {cell.strip()} is not a "
                        f"finite number")
    return v


def _check_positions(x: np.ndarray, names: list, lines: list, length: float, what: str):
    """x strictly increasing and covering the deck [0, length]: else the message (row and
    column of the offending x), or None."""
    bad = np.flatnonzero(np.diff(x) <= 0)
    if bad.size:
        r = int(bad[0]) + 1
        return (f"{_cell(r, 0, names, lines)}: {x[r]:g} m is not greater than the x above it "
                f"({x[r - 1]:g} m); x must increase strictly")
    if x[0] > 0:
        return (f"{_cell(0, 0, names, lines)}: the first x is {x[0]:g} m; the {what} must "
                f"start at the entry end of the deck (x <= 0)")
    if x[-1] < length:
        return (f"{_cell(x.size - 1, 0, names, lines)}: the last x is {x[-1]:g} m, short of "
                f"the deck's end at {length:g} m (bridge.length); the {what} must cover "
                f"the deck")
    return None


def modal_inputs(b, base_dir: Path, where: str = "", check_modes: bool = False) -> dict:
    """The keywords of core/modal_file.ModalFileBridge from [bridge] (model = "modal") and
    its files: every check that needs the file and the keys together, each error naming
    ``where`` (the case file), the key, the file, and the row and column (CaseError).
    check_modes: refuse a bridge.modes beyond the file's mode columns (the case's own
    value; the model clips a larger count, so that "auto"'s probe of three modes works on a
    smaller file)."""
    lead = f"{where}: " if where else ""
    path = _case_path(b.modes_file, base_dir)
    key = f"{lead}bridge.modes_file: {path}"
    names, data, lines, header = read_table(path, "modes file", f"{lead}bridge.modes_file")
    x, shapes = data[:, 0], data[:, 1:]
    n_modes = shapes.shape[1]
    if len(b.frequencies) != n_modes:
        raise CaseError(f"{key}: line {header} (the header): {n_modes} mode columns "
                        f"({names[1]} ... {names[-1]}, columns 2 to {n_modes + 1}) but "
                        f"bridge.frequencies has {len(b.frequencies)} values; give one "
                        f"frequency per mode column")
    if check_modes and b.modes != "auto" and b.modes > n_modes:
        raise CaseError(f"{lead}bridge.modes: {b.modes} modes asked for, but {path} holds "
                        f"{n_modes}; allowed: 1 to {n_modes}, or \"auto\"")
    for name, given in (("modal_masses", b.modal_masses), ("damping_ratio",
                                                           b.damping_ratio)):
        if isinstance(given, list) and len(given) != n_modes:
            raise CaseError(f"{lead}bridge.{name}: {len(given)} values for the {n_modes} mode "
                            f"columns of {path}; give one per mode column"
                            + (" (or one number for every mode)" if name == "damping_ratio"
                               else ""))
    length = float(x[-1]) if b.length is None else b.length
    problem = _check_positions(x, names, lines, length, "samples")
    if problem:
        raise CaseError(f"{key}: {problem}")
    supports = [0.0, length] if b.supports is None else list(b.supports)
    if supports[0] < 0 or supports[-1] > length:
        raise CaseError(f"{lead}bridge.supports: {supports[0]:g} to {supports[-1]:g} m; "
                        f"allowed: on the deck, 0 to {length:g} m")
    ei = b.ei()
    moments = _moment_shapes(b, base_dir, lead, n_modes, length)
    return {"x": x, "shapes": shapes, "frequencies": np.array(b.frequencies),
            "modal_masses": None if b.modal_masses is None else np.array(b.modal_masses),
            "damping_ratio": np.array(b.damping_ratio), "n_modes": b.modes,
            "length": length, "supports": np.array(supports), "flexural_rigidity": ei,
            "moment_shapes": moments,
            "influence": _influence_lines(b, base_dir, lead, supports, length,
                                          ei is not None or moments is not None)}


def _moment_shapes(b, base_dir: Path, lead: str, n_modes: int, length: float):
    """(x, (Q, M) modal moments) of moment_shapes_file, one column per mode column of the
    modes file, covering the deck; None where the case gives none."""
    if b.moment_shapes_file is None:
        return None
    path = _case_path(b.moment_shapes_file, base_dir)
    key = f"{lead}bridge.moment_shapes_file: {path}"
    names, data, lines, header = read_table(path, "moment shapes file",
                                            f"{lead}bridge.moment_shapes_file")
    if data.shape[1] - 1 != n_modes:
        raise CaseError(f"{key}: line {header} (the header): {data.shape[1] - 1} moment "
                        f"columns but bridge.modes_file has {n_modes} mode columns; give "
                        f"one per mode column, in the same order")
    problem = _check_positions(data[:, 0], names, lines, length, "moment shapes")
    if problem:
        raise CaseError(f"{key}: {problem}")
    return data[:, 0], data[:, 1:]


def _influence_lines(b, base_dir: Path, lead: str, supports: list, length: float,
                     moments: bool) -> dict:
    """{(point label, "displacement" | "moment"): (x, values)} of static_influence_file."""
    from ..core.modal_file import span_points

    if b.static_influence_file is None:
        return {}
    path = _case_path(b.static_influence_file, base_dir)
    key = f"{lead}bridge.static_influence_file: {path}"
    names, data, lines, header = read_table(path, "static influence file",
                                            f"{lead}bridge.static_influence_file")
    labels = span_points(supports)[1]
    allowed = [f"{lab}_{q}" for lab in labels for q in ("displacement", "moment")]
    out = {}
    for j, name in enumerate(names[1:], start=1):
        if name not in allowed or name in names[1:j]:
            why = "appears twice" if name in names[1:j] else "is not an output point's line"
            raise CaseError(f"{key}: line {header} (the header), column {j + 1}: {name!r} "
                            f"{why}; allowed: {', '.join(allowed)} (the default output "
                            f"points of bridge.supports)")
        label, quantity = name.rsplit("_", 1)
        if quantity == "moment" and not moments:
            raise CaseError(f"{key}: column {j + 1} ({name}): a moment line needs "
                            f"bridge.flexural_rigidity or bridge.moment_shapes_file "
                            f"(without them the bridge gives no moments)")
        out[(label, quantity)] = (data[:, 0], data[:, j])
    problem = _check_positions(data[:, 0], names, lines, length, "influence lines")
    if problem:
        raise CaseError(f"{key}: {problem}")
    return out


def check_bridge_inputs(case: Case, base_dir: Path, where: str) -> None:
    """The bridge's data files and the keys that go with them, for one grid point's case,
    with messages naming ``where`` (CaseError): its model's check (study/models; a model
    without files has none)."""
    check = bridge_inputs_check(case.bridge)
    if check is not None:
        check(case.bridge, base_dir, where)


def bridge_inputs_check(bridge):
    """The check of a bridge model's data files (study/models: Model.check), None for a
    model without files (a grid of its variants has nothing to check)."""
    from .models import BRIDGE_MODELS

    return BRIDGE_MODELS[bridge.model].check
