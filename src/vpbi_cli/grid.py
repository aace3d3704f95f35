"""Sweep expansion: the [sweep] table of a case into grid points.

Axis names: the shorthands below, any numeric key by its dotted path
("vehicle.body_mass"), or a choice key with a list of names ("pavement.model"). Values: a list, or {start, stop, step} (stop included when it falls on
the grid) or {start, stop, num}. ``combine = "product"`` (default; the first axis varies
slowest) or ``"zip"`` (equal lengths). ``contact_patch`` takes [length, width] pairs.
"""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass

import numpy as np

from .case import Case, CaseError, is_finite_number

SHORTHANDS = {
    "span": ("bridge.span",),
    "speed": ("vehicle.speed",),
    "speed_kmh": ("vehicle.speed_kmh",),
    "contact_patch": ("pavement.contact_length", "pavement.contact_width"),
    "Kp": ("pavement.stiffness",),
    "Cp": ("pavement.damping",),
}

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
    axes: tuple
    combine: str

    @property
    def size(self) -> int:
        if not self.axes:
            return 1
        if self.combine == "zip":
            return len(self.axes[0].values)
        return math.prod(len(a.values) for a in self.axes)

    def points(self):
        """Yield (axis_columns: dict, settings: dict path -> value) in grid order."""
        if not self.axes:
            yield {}, {}
            return
        seqs = [a.values for a in self.axes]
        combos = zip(*seqs) if self.combine == "zip" else itertools.product(*seqs)
        for combo in combos:
            cols, sets = {}, {}
            for ax, val in zip(self.axes, combo):
                for path, col, v in zip(ax.paths, ax.columns, val):
                    cols[col] = v
                    sets[path] = v
            yield cols, sets

    @property
    def columns(self) -> list:
        return [c for a in self.axes for c in a.columns]


def _path_kind(path: str, case: Case | None = None):
    """'number', 'choice' (a Literal such as pavement.model) or None if not sweepable."""
    m = re.fullmatch(r"traffic\[(\d+)\]\.(\w+)", path)
    if m:
        from .case import TrafficCfg

        if case is None or case.traffic is None or int(m.group(1)) >= len(case.traffic):
            return None
        field = TrafficCfg.model_fields.get(m.group(2))
        if field is None:
            return None
        ann = str(field.annotation)
        if "Literal" in ann:
            return "choice"
        return "number" if ("float" in ann or "int" in ann) else None
    parts = path.split(".")
    if len(parts) != 2:
        return None
    section = Case.model_fields.get(parts[0])
    if section is None or parts[0] in ("sweep", "study"):
        return None
    model = section.annotation
    field = model.model_fields.get(parts[1])
    if field is None:
        for f in model.model_fields.values():
            if f.alias == parts[1]:
                field = f
        if field is None:
            return None
    ann = str(field.annotation)
    if "Literal" in ann:
        return "choice"
    if ("float" in ann or "int" in ann) and "str" not in ann and "bool" not in ann:
        return "number"
    return None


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
            return [float(v) for v in np.linspace(start, stop, num)]
        step = float(spec["step"])
        if step == 0 or (stop - start) * step < 0:
            raise CaseError(f"{where}.step: must be non-zero and go from start towards stop "
                            f"(got start={start}, stop={stop}, step={step})")
        n = int(math.floor((stop - start) / step + 1e-9)) + 1
        return [round(start + i * step, 12) for i in range(n)]
    if isinstance(spec, list):
        if not spec:
            raise CaseError(f"{where}: the list of values is empty")
        return spec
    raise CaseError(f"{where}: expected a list of values or a {{start, stop, step}} table "
                    f"(got {spec!r})")


def build_grid(case: Case, file: str) -> Grid:
    sweep = dict(case.sweep)
    combine = sweep.pop("combine", "product")
    if combine not in ("product", "zip"):
        raise CaseError(f"{file}: sweep.combine: must be 'product' or 'zip' (got {combine!r})")
    axes = []
    for name, spec in sweep.items():
        kind = "number"
        if name in SHORTHANDS:
            paths = SHORTHANDS[name]
        elif _path_kind(name, case):
            paths = (name,)
            kind = _path_kind(name, case)
        else:
            raise CaseError(
                f"{file}: sweep.{name}: unknown axis; allowed: {', '.join(SHORTHANDS)}, a "
                f"numeric key by its dotted path such as \"vehicle.body_mass\", or a choice "
                f"key such as \"pavement.model\"")
        if kind == "choice":
            if not isinstance(spec, list) or not spec or not all(isinstance(x, str)
                                                                 for x in spec):
                raise CaseError(f"{file}: sweep.{name}: expected a list of names "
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
                    raise CaseError(f"{file}: sweep.{name}[{i}]: must be a number (got {x!r})")
            tuples.append(tuple(float(x) if isinstance(x, float) else x for x in v))
        cols = AXIS_COLUMNS.get(name, (name,))
        axes.append(Axis(name, paths, tuples, cols))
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
    _check_speed(case, seen, file)
    return Grid(tuple(axes), combine)


def _check_speed(case: Case, swept: dict, file: str):
    if case.traffic is not None:
        for i, v in enumerate(case.traffic):
            _check_one_speed(v, f"traffic[{i}]", swept, file)
        return
    _check_one_speed(case.vehicle, "vehicle", swept, file)


def _check_one_speed(v, sec: str, swept: dict, file: str):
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
    m = re.fullmatch(r"traffic\[(\d+)\]\.(\w+)", path)
    if m:
        node, key = raw["traffic"][int(m.group(1))], m.group(2)
    else:
        section, key = path.split(".")
        node = raw.setdefault(section, {})
    node[key] = value
    if key == "speed":
        node.pop("speed_kmh", None)
    elif key == "speed_kmh":
        node.pop("speed", None)
