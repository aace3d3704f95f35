"""Sweep expansion: the [sweep] table of a case into grid points.

Axis names: the shorthands below, any numeric key by its dotted path
("vehicle.body_mass"), a choice key with a list of names ("pavement.model"), or a bridge's
data file with a list of file names (FILE_AXES: "bridge.modes_file" swept with its
"bridge.frequencies", combine = "zip"). Values: a list, or {start, stop, step} (stop included when it falls on
the grid) or {start, stop, num}. ``combine = "product"`` (default; the first axis varies
slowest) or ``"zip"`` (equal lengths). ``contact_patch`` takes [length, width] pairs.
"""

from __future__ import annotations

import copy
import itertools
import math
import re
import typing
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel

from ..fmt import count
from .models.settings import declared_unit
from .schema import Case, CaseError, is_finite_number
from .schema import _field_named as _field

SHORTHANDS = {
    "span": ("bridge.span",),
    "speed": ("vehicle.speed",),
    "speed_kmh": ("vehicle.speed_kmh",),
    "contact_patch": ("pavement.contact_length", "pavement.contact_width"),
    "Kp": ("pavement.stiffness",),
    "Cp": ("pavement.damping",),
}

# list-of-tables keys swept as whole lists ("bridge.damage" = [[], [{...}]]): each value
# replaces the list; their entries' keys are swept by index as well ("bridge.damage[0]...")
TABLE_LIST_AXES = ("bridge.damage",)

# the bridge's data-file keys (relative to the case file, as in the case), which can be
# swept by name: a modes file with its frequencies and static lines (combine = "zip"), or an
# OpenSees script; the one list of them (data_file_paths, the resolved case.toml)
FILE_AXES = ("bridge.modes_file", "bridge.static_influence_file", "bridge.moment_shapes_file",
             "bridge.script")

# summary column names for the shorthand axes (contact_patch gives two columns)
AXIS_COLUMNS = {
    "contact_patch": ("contact_length", "contact_width"),
}


@dataclass(frozen=True)
class Axis:
    name: str
    paths: tuple  # dotted key paths this axis sets
    values: list  # each a tuple, one entry per path
    columns: tuple


@dataclass(frozen=True)
class Grid:
    """The points of a study: the [sweep] axes combined by ``combine``, then (the last
    ``sample`` axes) a sampling design of [sample], one row per point, varying fastest:
    every grid point sampled. ``blocks`` are the groups of axes that vary together."""

    axes: tuple
    combine: str
    sample: int = 0  # the last axes: the sampling design's inputs (study/sample.py)
    design: object = None  # study/sample.Design: what the design is (None: no [sample])

    @property
    def blocks(self) -> tuple:
        """Tuples of axis indices that vary together, the slowest first: one per axis of
        a product, one of all axes of a zip, and one of the sample's inputs."""
        k = len(self.axes) - self.sample
        out = [] if k == 0 else ([tuple(range(k))] if self.combine == "zip"
                                 else [(i,) for i in range(k)])
        if self.sample:
            out.append(tuple(range(k, len(self.axes))))
        return tuple(out)

    @property
    def block_sizes(self) -> tuple:
        return tuple(len(self.axes[b[0]].values) for b in self.blocks)

    @property
    def size(self) -> int:
        return math.prod(self.block_sizes) if self.axes else 1

    def key(self) -> str:
        """What tells two grids apart (a worker's Study is kept by it): the sweep axes as
        written out, a design by its specification (its values follow from it)."""
        if not self.sample:
            return repr(self)
        return repr((self.axes[:len(self.axes) - self.sample], self.combine, self.design))

    def points(self):
        """Yield (axis_columns: dict, settings: dict path -> value) in grid order."""
        if not self.axes:
            yield {}, {}
            return
        if self.sample:
            for i in range(self.size):
                yield self.point(i)
            return
        seqs = [a.values for a in self.axes]
        combos = zip(*seqs) if self.combine == "zip" else itertools.product(*seqs)
        for combo in combos:
            yield self._settings(combo)

    def point(self, i: int):
        """Grid point i (0-based, grid order) without expanding the grid: the index read
        in mixed radix over the blocks, the first block the most significant digit."""
        if not 0 <= i < self.size:
            raise IndexError(f"grid point {i} out of range (grid of {self.size})")
        if not self.axes:
            return {}, {}
        digits = []
        for n in reversed(self.block_sizes):
            i, k = divmod(i, n)
            digits.append(k)
        combo = [None] * len(self.axes)
        for block, d in zip(self.blocks, digits[::-1]):
            for a in block:
                combo[a] = self.axes[a].values[d]
        return self._settings(combo)

    def _settings(self, combo):
        cols, sets = {}, {}
        for ax, val in zip(self.axes, combo):
            for path, col, v in zip(ax.paths, ax.columns, val):
                cols[col] = column_value(v)
                sets[path] = v
        return cols, sets

    def axis(self, name: str) -> Axis:
        return next(a for a in self.axes if a.name == name)

    @property
    def columns(self) -> list:
        return [c for a in self.axes for c in a.columns]


_SEGMENT = re.compile(r"(\w+)(?:\[(\d+|\*)\])?$")


def _unwrap_optional(ann):
    """The value type of Optional[T], of a number-or-"auto" key (solver.dt, bridge.modes)
    and of a number-or-list key (bridge.damping_ratio): swept as numbers."""
    if typing.get_origin(ann) is typing.Union:
        args = [a for a in typing.get_args(ann)
                if a is not type(None) and not (typing.get_origin(a) is typing.Literal
                                                and typing.get_args(a) == ("auto",))]
        if len(args) == 2 and list[float] in args and float in args:
            args = [float]
        if len(args) == 1:
            ann = args[0]
    if typing.get_origin(ann) is typing.Annotated:
        ann = typing.get_args(ann)[0]
    return ann


def _path_kind(path: str, case: Case | None = None):
    """'number', 'choice' (a Literal such as pavement.model), 'list' (a list of numbers such
    as bridge.spans), 'tables' (a whole list of tables: TABLE_LIST_AXES), 'file' (a data
    file by name: FILE_AXES) or None if the path is not sweepable.

    Paths are dotted keys; a list of tables is indexed 0-based (``traffic[1].speed_kmh``,
    ``vehicle.axles[2].mass``) or with ``[*]`` for every entry (``traffic[*].speed_kmh``).
    """
    parts = path.split(".")
    if len(parts) < 2 or parts[0] in ("sweep", "study"):
        return None
    model, ann = Case, None
    for i, part in enumerate(parts):
        m = _SEGMENT.fullmatch(part)
        if m is None or model is None:
            return None
        f = _field(model, m.group(1))
        if f is None:
            return None
        ann = _unwrap_optional(f.annotation)
        if m.group(2) is not None:
            if typing.get_origin(ann) is not list:
                return None
            if m.group(1) == "traffic" and m.group(2) != "*" and (
                    case is None or case.traffic is None
                    or int(m.group(2)) >= len(case.traffic)):
                return None
            ann = typing.get_args(ann)[0]
        last = i == len(parts) - 1
        if not last:
            model = ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None
    if path in TABLE_LIST_AXES:
        return "tables"
    if path in FILE_AXES:
        return "file"
    if typing.get_origin(ann) is typing.Literal:
        return "choice"
    if typing.get_origin(ann) is list and _unwrap_optional(typing.get_args(ann)[0]) in (
            float, int):
        return "list"
    if ann is int:
        return "integer"
    if ann is float:
        return "number"
    return None


def key_unit(path: str) -> str:
    """The unit a case key declares (study/models/settings.Key) by its dotted path; "-" for
    a key that has none (a pure number, a choice, a file)."""
    model, f = Case, None
    for part in path.split("."):
        m = _SEGMENT.fullmatch(part)
        if m is None or model is None:
            return "-"
        f = _field(model, m.group(1))
        if f is None:
            return "-"
        ann = _unwrap_optional(f.annotation)
        if m.group(2) is not None and typing.get_origin(ann) is list:
            ann = typing.get_args(ann)[0]
        model = ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None
    return (declared_unit(f) if f is not None else None) or "-"


def key_bounds(path: str, case: Case | None = None):
    """The range a numeric case key accepts (study/distributions.Bounds) from its field's
    rules (ge, gt, le, lt) by its dotted path; the first section's own model where the
    case has it (the bounds of the model in use)."""
    from .distributions import Bounds

    model, f, first = Case, None, True
    for part in path.split("."):
        m = _SEGMENT.fullmatch(part)
        if m is None or model is None:
            return Bounds()
        if first and case is not None and m.group(2) is None and isinstance(
                getattr(case, m.group(1), None), BaseModel):
            f = _field(type(getattr(case, m.group(1))), m.group(1)) and None
            model, first = type(getattr(case, m.group(1))), False
            continue
        first = False
        f = _field(model, m.group(1))
        if f is None:
            return Bounds()
        ann = _unwrap_optional(f.annotation)
        if m.group(2) is not None and typing.get_origin(ann) is list:
            ann = typing.get_args(ann)[0]
        model = ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None
    if f is None:
        return Bounds()
    lo = hi = None
    lo_open = hi_open = False
    for rule in f.metadata:
        for attr, is_lo, is_open in (("ge", True, False), ("gt", True, True),
                                     ("le", False, False), ("lt", False, True)):
            v = getattr(rule, attr, None)
            if v is None:
                continue
            if is_lo and (lo is None or v >= lo):
                lo, lo_open = float(v), is_open
            elif not is_lo and (hi is None or v <= hi):
                hi, hi_open = float(v), is_open
    return Bounds(lo, lo_open, hi, hi_open, _path_kind(path, case) == "integer")


def _path_problem(path: str, case: Case) -> str | None:
    """Why an axis path that names real keys would set nothing or too much, else None: a
    list index past MAX_PARTS, '[i]' or '[*]' on a list the case does not have."""
    from .schema import MAX_PARTS

    if path.split(".")[0] == "fatigue":
        return ("the [fatigue] section is one S-N curve for the whole case and is not swept; "
                "allowed: a case file per section or detail (the moment ranges, which do not "
                "depend on it, are the same in each)")
    if path == "bridge.span" and getattr(case.bridge, "spans", None) is not None:
        return "the bridge is continuous (bridge.spans): sweep \"bridge.spans\" instead"
    if path in ("pavement.stiffness", "pavement.damping") and case.pavement.model == "rigid" \
            and "pavement.model" not in case.sweep:
        return "the pavement is rigid (pavement.model = \"rigid\"): K_p, C_p have no effect"
    nodes = [case]
    for part in path.split(".")[:-1]:
        m = _SEGMENT.fullmatch(part)
        if m is None:
            return None
        name, idx = m.group(1), m.group(2)
        nxt = []
        for node in nodes:
            val = getattr(node, name, None)
            if idx is None:
                nxt.append(val)
                continue
            if idx != "*" and int(idx) >= MAX_PARTS:
                return f"index {idx} is out of range; lists hold at most {MAX_PARTS} entries"
            if idx == "*" and not val:
                sec = "[[traffic]]" if name == "traffic" else f"{name} entries"
                return (f"[*] matches nothing: the case has no {sec} to set (give the "
                        f"entries, or sweep the plain key)")
            if name in ("traffic", "mix") and idx != "*" and (
                    val is None or int(idx) >= len(val)):
                have = len(val) if val else 0
                sec = "[[traffic]]" if name == "traffic" else "[[stream.mix]]"
                return f"the case has {have} {sec} entries (0-based index {idx})"
            if name == "damage" and idx != "*" and (val is None or int(idx) >= len(val)):
                return (f"the case has {len(val) if val else 0} bridge.damage zones (0-based "
                        f"index {idx}): give the zone in [bridge] (damage = [{{x_start, "
                        f"x_end, stiffness_factor}}]) and sweep its key")
            nxt.extend(val if idx == "*" else [None])
        nodes = [n for n in nxt if n is not None]
        if not nodes:
            return None
    return None


def column_value(v):
    """A grid value as stored in the summary: lists as text, '[30, 30]' (bridge.spans),
    '[{x_start = 10, x_end = 12, stiffness_factor = 0.5}]' (bridge.damage)."""
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_item_text(x) for x in v) + "]"
    return v


def _item_text(x) -> str:
    """One entry of a list value as text: a number by %g, a table as {key = value, ...}."""
    if isinstance(x, dict):
        return "{" + ", ".join(f"{k} = {_item_text(val)}" for k, val in x.items()) + "}"
    return f"{x:g}" if is_finite_number(x) else repr(x)


def _expand_values(name: str, spec, file: str) -> list:
    where = f"{file}: sweep.{name}"
    if isinstance(spec, dict):
        keys = set(spec)
        if not ({"start", "stop"} <= keys and keys <= {"start", "stop", "step", "num"}) or (
                ("step" in keys) == ("num" in keys)):
            raise CaseError(f"{where}: a range needs start, stop and one of step or num "
                            f"(got keys {sorted(keys)})")
        for k, v in spec.items():
            if not is_finite_number(v):
                raise CaseError(f"{where}.{k}: must be a number (got {v!r})")
        start, stop = float(spec["start"]), float(spec["stop"])
        if "num" in spec:
            num = spec["num"]
            if not isinstance(num, int) or num < 1:
                raise CaseError(f"{where}.num: must be an integer >= 1 (got {num!r})")
            _check_axis_length(where, num)
            return [float(v) for v in np.linspace(start, stop, num)]
        step = float(spec["step"])
        if step == 0 or (stop - start) * step < 0:
            raise CaseError(f"{where}.step: must be non-zero and go from start towards stop "
                            f"(got start={start}, stop={stop}, step={step})")
        n_float = (stop - start) / step + 1
        _check_axis_length(where, n_float)
        n = int(math.floor((stop - start) / step + 1e-9)) + 1
        return [round(start + i * step, 12) for i in range(n)]
    if isinstance(spec, list):
        if not spec:
            raise CaseError(f"{where}: the list of values is empty")
        return spec
    raise CaseError(f"{where}: expected a list of values or a {{start, stop, step}} table "
                    f"(got {spec!r})")


MAX_AXIS_VALUES = 1_000_000


def _check_axis_length(where: str, n: float) -> None:
    """A range is expanded into a list: bound it before it is made."""
    if n > MAX_AXIS_VALUES:
        raise CaseError(f"{where}: the range has {count(n)} values; allowed: at most "
                        f"{MAX_AXIS_VALUES:,} per axis (a larger step or a smaller num)")


def build_grid(case: Case, file: str) -> Grid:
    sweep = dict(case.sweep)
    combine = sweep.pop("combine", "product")
    if combine not in ("product", "zip"):
        raise CaseError(f"{file}: sweep.combine: must be 'product' or 'zip' (got {combine!r})")
    axes = []
    for name, spec in sweep.items():
        kind = "number"
        if not isinstance(name, str) or len(name) > 200:
            raise CaseError(f"{file}: sweep: axis name too long")
        problem = _path_problem(SHORTHANDS[name][0] if name in SHORTHANDS and len(
            SHORTHANDS[name]) == 1 else name, case)
        if problem:
            raise CaseError(f"{file}: sweep.{name}: {problem}")
        if name in SHORTHANDS:
            paths = SHORTHANDS[name]
        elif _path_kind(name, case):
            paths = (name,)
            kind = _path_kind(name, case)
        else:
            raise CaseError(
                f"{file}: sweep.{name}: unknown axis; allowed: {', '.join(SHORTHANDS)}, a "
                f"numeric key by its dotted path such as \"vehicle.body_mass\", "
                f"\"traffic[1].speed_kmh\" or \"vehicle.axles[0].mass\", a choice key such "
                f"as \"pavement.model\", a list key such as \"bridge.spans\", or a data file: "
                f"{', '.join(FILE_AXES)}")
        if kind == "list":
            if not isinstance(spec, list) or not spec:
                raise CaseError(f"{file}: sweep.{name}: expected a list of lists of numbers, "
                                f"e.g. [[30, 30], [20, 25, 20]] (got {spec!r})")
            for i, v in enumerate(spec):
                if not isinstance(v, list) or not v or not all(
                        is_finite_number(x) and x > 0 for x in v):
                    raise CaseError(f"{file}: sweep.{name}[{i}]: expected a non-empty list of "
                                    f"positive numbers (got {v!r})")
            axes.append(Axis(name, paths, [([float(x) for x in v],) for v in spec], (name,)))
            continue
        if kind == "tables":
            axes.append(_tables_axis(name, spec, file))
            continue
        if kind in ("choice", "file"):
            if not isinstance(spec, list) or not spec or not all(
                    isinstance(x, str) and x for x in spec):
                what = "file names" if kind == "file" else "names"
                raise CaseError(f"{file}: sweep.{name}: expected a list of {what} "
                                f"(got {spec!r})")
            axes.append(Axis(name, paths, [(x,) for x in spec], (name,)))
            continue
        values = _expand_values(name, spec, file)
        tuples = []
        for i, v in enumerate(values):
            v = tuple(v) if isinstance(v, (list, tuple)) else (v,)
            if len(v) != len(paths):
                shape = "[length, width] pairs" if len(paths) == 2 else "single numbers"
                raise CaseError(f"{file}: sweep.{name}[{i}]: expected {shape} (got {values[i]!r})")
            for x in v:
                if not is_finite_number(x):
                    raise CaseError(f"{file}: sweep.{name}[{i}]: must be a finite number "
                                    f"(got {x!r})")
            if kind == "integer":
                if not all(float(x).is_integer() for x in v):
                    raise CaseError(f"{file}: sweep.{name}[{i}]: must be a whole number "
                                    f"(got {values[i]!r})")
                v = tuple(int(x) for x in v)
            tuples.append(tuple(float(x) if isinstance(x, float) else x for x in v))
        cols = AXIS_COLUMNS.get(name, (name,))
        axes.append(Axis(name, paths, tuples, cols))
    _check_inside_tables(axes, file)
    if combine == "zip" and axes:
        lengths = {a.name: len(a.values) for a in axes}
        if len(set(lengths.values())) > 1:
            raise CaseError(f"{file}: sweep: combine = 'zip' needs axes of equal length "
                            f"(got {lengths})")
    seen = {}
    for a in axes:
        for p in a.paths:
            if p in seen:
                raise CaseError(f"{file}: sweep.{a.name}: sets {p}, already set by "
                                f"sweep.{seen[p]}")
            seen[p] = a.name
    from .sample import sample_axes

    sampled, design = sample_axes(case, file, seen)
    for a in sampled:
        seen.update({p: a.name for p in a.paths})
    _check_speed(case, seen, file)
    return Grid(tuple(axes + sampled), combine, len(sampled), design)


def _tables_axis(name: str, spec, file: str) -> Axis:
    """The axis of a whole list of tables (TABLE_LIST_AXES): each value a list of tables,
    [] allowed (bridge.damage = []: a healthy deck); the tables' keys are checked per grid
    point by the schema."""
    where = f"{file}: sweep.{name}"
    if not isinstance(spec, list) or not spec:
        raise CaseError(f"{where}: expected a list of lists of tables, e.g. [[], [{{x_start = "
                        f"10, x_end = 12, stiffness_factor = 0.5}}]] (got {spec!r})")
    for i, v in enumerate(spec):
        if not isinstance(v, list) or not all(isinstance(t, dict) for t in v):
            raise CaseError(f"{where}[{i}]: expected a list of tables ({{key = value, ...}}; "
                            f"[] for none) (got {v!r})")
    return Axis(name, (name,), [(v,) for v in spec], (name,))


def _check_inside_tables(axes, file: str) -> None:
    """An axis on a key inside a list that another axis replaces as a whole is refused
    (which of the two wins would depend on the axis order)."""
    for whole in (a for a in axes if a.name in TABLE_LIST_AXES):
        inner = [a.name for a in axes if a.name.startswith(whole.name + "[")]
        if inner:
            raise CaseError(f"{file}: sweep.{inner[0]}: sets a key inside the list that "
                            f"sweep.{whole.name} replaces as a whole; sweep one or the other")


def _check_speed(case: Case, swept: dict, file: str):
    if case.stream is not None:  # each mix entry's speed_kmh is required by its schema
        return
    if case.traffic is not None:
        for i, v in enumerate(case.traffic):
            _check_one_speed(v, f"traffic[{i}]", swept, file)
        return
    _check_one_speed(case.vehicle, "vehicle", swept, file)


def _check_one_speed(v, sec: str, swept: dict, file: str):
    star = sec.replace("]", "").split("[")[0] + "[*]" if "[" in sec else None
    swept = {(f"{sec}." + p.split(".", 1)[1] if star and p.startswith(star + ".") else p): a
             for p, a in swept.items()}
    swept_speed = [p for p in (f"{sec}.speed", f"{sec}.speed_kmh") if p in swept]
    if len(swept_speed) == 2:
        raise CaseError(f"{file}: sweep: sweep either speed or speed_kmh, not both")
    if swept_speed:
        other = "speed_kmh" if swept_speed[0] == f"{sec}.speed" else "speed"
        if getattr(v, other) is not None:
            raise CaseError(f"{file}: {sec}.{other}: the speed is swept by sweep."
                            f"{swept[swept_speed[0]]}; remove {sec}.{other}")
        return
    if v.speed is None and v.speed_kmh is None:
        raise CaseError(f"{file}: {sec}: give exactly one of speed [m/s] or speed_kmh "
                        f"[km/h] (or sweep one of them); neither is set")
    if v.speed is not None and v.speed_kmh is not None:
        raise CaseError(f"{file}: {sec}: give exactly one of speed [m/s] or speed_kmh "
                        f"[km/h]; both are set")


def set_path(raw: dict, path: str, value) -> None:
    """Set a dotted key path in a raw case dict, creating tables and list entries as needed;
    ``name[*]`` sets the key in every existing entry of that list."""
    nodes = [raw]
    parts = path.split(".")
    for part in parts[:-1]:
        m = _SEGMENT.fullmatch(part)
        name, idx = m.group(1), m.group(2)
        nxt = []
        for node in nodes:
            if idx is None:
                nxt.append(node.setdefault(name, {}))
                continue
            lst = node.setdefault(name, [])
            if idx == "*":
                nxt.extend(lst)
                continue
            while len(lst) <= int(idx):
                lst.append({})
            nxt.append(lst[int(idx)])
        nodes = nxt
    for node in nodes:
        set_leaf(node, parts[-1], value)


def set_leaf(table: dict, key: str, value) -> None:
    """Set ``key`` of one raw table to (a copy of) ``value``; a speed set replaces the
    other unit's (speed and speed_kmh exclude each other)."""
    table[key] = value if type(value) in (int, float, str, bool) else copy.deepcopy(value)
    if key == "speed":
        table.pop("speed_kmh", None)
    elif key == "speed_kmh":
        table.pop("speed", None)
