"""The metrics pipeline: every summary quantity of a scenario is a registered ``Metric``.

A metric declares its columns (core.contracts.Column: name, unit, label, description) and
computes them from a solved scenario through a ``Context``: the kernel's running statistics
per channel (max, min and their times: ``ctx.stat``), the full-rate histories of the
channels it asked for in ``needs`` (``ctx.signal``), and the values of the metrics before it
(``ctx.values``: DAF reads the peak and the static reference). So a run with
``output.histories = false`` still reports metrics that are not peaks.

Register with ``register(metric)``; the registry's order is the order of computation and of
the summary's columns. A metric's file registers it on import (peaks, indices, comfort
below, codes, fatigue); a test or a user module may register its own.
"""

from __future__ import annotations

import functools
import math
from typing import Protocol, runtime_checkable

import numpy as np

from ..contracts import Column

METRICS: dict = {}


@runtime_checkable
class Metric(Protocol):
    name: str
    columns: tuple  # of Column
    # optional: ``default = False`` makes it a metric the case asks for (output.metrics)

    def needs(self, ctx: "Context") -> tuple:
        """Channel names whose full-rate histories compute() reads (may be empty)."""

    def compute(self, ctx: "Context") -> dict:
        """{column name (suffixed, see Column.per): value in the column's unit}."""

    # optional: ``compute_many(ctxs) -> {column name: [value per ctx]}``, the values
    # compute() gives for each of several contexts at once (compute_batch hands it the
    # solved scenarios of a batch that share one channel layout: one vehicle, output points
    # and metrics; their bridges may differ). A metric without it is computed per scenario.


def register(metric) -> None:
    """Add (or replace) a metric under its name."""
    METRICS[metric.name] = metric


def unregister(name: str) -> None:
    METRICS.pop(name, None)


class Context:
    """What a metric sees of one scenario: ``sc`` (core.solver.Scenario), ``res``
    (ScenarioResult), ``vehicles`` [(k, suffix, contact indices)], ``points`` [(label,
    x [m])], ``values`` (columns computed so far); ``naming`` (the vehicles' suffixes, the
    points' labels): what the scenario's column names depend on."""

    def __init__(self, sc, res=None, names=(), shared=None):
        self.sc, self.res, self.values = sc, res, {}
        # per solve() call: what scenarios of the batch share (road realisations of a grid
        # point have the same bridge, vehicle and kinematics: one static reference)
        self.shared = {} if shared is None else shared
        self.names = list(names) if res is None else res.channels
        # vehicles and points depend on the vehicle and the output points only: once per
        # distinct pair over the batch (realisations and speeds of a grid point share them)
        veh = sc.vehicle
        xp, labels = sc.points()
        key = ("context", id(veh), labels, xp.tobytes())
        if key not in self.shared:
            groups = veh.groups or ((1, tuple(range(veh.n_contacts))),)
            vehicles = [(k, "" if k == 1 else f"_v{k}", idx) for k, idx in groups]
            points = list(zip(labels, (float(x) for x in xp)))
            # (the vehicle is kept so that its id stays its own)
            self.shared[key] = (vehicles, points, veh,
                                (tuple(s for _, s, _ in vehicles), tuple(labels)))
        vehicles, points, _, self.naming = self.shared[key]
        self.vehicles, self.points = list(vehicles), list(points)

    def has(self, channel: str) -> bool:
        return channel in self._names

    @functools.cached_property
    def _names(self) -> frozenset:
        # the channel list of a result is shared by the scenarios of one layout (solve())
        key = ("names", id(self.names))
        hit = self.shared.get(key)
        if hit is None or hit[0] is not self.names:
            hit = self.shared[key] = (self.names, frozenset(self.names))
        return hit[1]

    def stat(self, channel: str) -> np.ndarray:
        """(max, min, t_max, t_min) of a channel over the run (vehicle and contact channels:
        while a patch of the batch's vehicle is on the deck)."""
        return self.res.stat(channel)

    def signal(self, channel: str) -> np.ndarray:
        """The full-rate history of a channel named in needs()."""
        return self.res.signals[channel]

    @property
    def t(self) -> np.ndarray:
        return self.res.signals["t"]

    def deck_window(self, idx) -> tuple:
        """(t_on, t_off) [s]: from the first of these contacts' patches touching the deck to
        the last one leaving it."""
        sc, L = self.sc, self.sc.bridge.length
        on, off = math.inf, -math.inf
        for i in idx:
            a, x0, v = sc.vehicle.contacts[i].length, sc.x0s[i], sc.speeds[i]
            if sc.accelerating:  # (a vehicle that stops on the deck stays on it)
                t_in = sc.time_at(i, -0.5 * a if v > 0 else L + 0.5 * a)
                t_out = min(sc.time_at(i, L + 0.5 * a if v > 0 else -0.5 * a),
                            sc.exit_time)
            else:
                t_in = ((-0.5 * a - x0) / v) if v > 0 else ((x0 - L - 0.5 * a) / -v)
                t_out = ((L + 0.5 * a - x0) / v) if v > 0 else ((x0 + 0.5 * a) / -v)
            on, off = min(on, max(t_in, 0.0)), max(off, t_out)
        return on, off


def column_names(col: Column, ctx: Context) -> list:
    """The summary names of a column in this scenario (vehicle suffixes, point labels)."""
    if col.per == "vehicle":
        return [col.name + sfx for _, sfx, _ in ctx.vehicles]
    if col.per == "point":
        return [col.name.format(point=lab) for lab, _ in ctx.points]
    return [col.name]


def is_default(metric) -> bool:
    """Computed for every scenario (True unless the metric says ``default = False``: an
    optional one, computed where the case's output.metrics names it)."""
    return getattr(metric, "default", True)


def _selected(metrics, sc=None):
    """The given metrics, or the registry's defaults plus the optional ones the scenario
    asks for (Scenario.metrics: names, or "all")."""
    if metrics is not None:
        return list(metrics)
    extra = () if sc is None else sc.metrics
    return [m for m in METRICS.values()
            if is_default(m) or "all" in extra or m.name in extra]


def history_needs(sc, names, metrics=None) -> tuple:
    """Channel names the metrics need as full-rate histories for this scenario."""
    ctx = Context(sc, None, names)
    out = []
    for m in _selected(metrics, sc):
        out += [c for c in m.needs(ctx) if c not in out]
    return tuple(out)


def compute_metrics(sc, res, metrics=None, shared=None) -> None:
    """Fill ``res.peaks`` with every column of the metrics (NaN where not computed: a failed
    scenario, or a quantity that does not apply). ``shared``: a dict kept over one batch."""
    compute_batch([sc], [res], metrics, shared)


def compute_batch(scenarios, results, metrics=None, shared=None) -> None:
    """compute_metrics for every (scenario, result) of a batch, with the same values: the
    results of one channel layout (the same ``channels`` list, as solve() makes them) are
    computed together, each metric's compute_many over all of them where it has one."""
    shared = {} if shared is None else shared
    groups = {}
    which = None if metrics is None else tuple(id(m) for m in metrics)
    for sc, res in zip(scenarios, results):
        ctx = Context(sc, res, shared=shared)
        # (ctx.naming: the vehicles' suffixes and the points' labels, which name columns)
        key = ("columns", which, sc.metrics, ctx.naming)
        if key not in shared:
            ms = _selected(metrics, sc)
            shared[key] = (ms, [name for m in ms for c in m.columns
                                for name in column_names(c, ctx)], metrics)
        ms, names, _ = shared[key]
        res.peaks = dict.fromkeys(names, math.nan)
        if not res.ok:
            continue
        ctx.values = res.peaks
        finite = res.signals is None or all(np.isfinite(v).all()
                                            for v in res.signals.values())
        groups.setdefault((key, id(res.channels)), (ms, res.channels, []))[2].append(
            (ctx, finite))
    for ms, _, members in groups.values():
        if len(members) > 1:
            # every member's stats in one array, for stacked_stats
            stack = np.stack([ctx.res.stats for ctx, _ in members])
            for k, (ctx, _) in enumerate(members):
                ctx.stack = (stack, k)
        for m in ms:
            # a degenerate run is failed by its non-finite peaks
            ctxs = [ctx for ctx, finite in members if finite or not m.needs(ctx)]
            many = getattr(m, "compute_many", None)
            if many is None or len(ctxs) < 2:
                for ctx in ctxs:
                    ctx.res.peaks.update(m.compute(ctx))
                continue
            out = many(ctxs)
            names = list(out)
            for ctx, values in zip(ctxs, zip(*out.values())):
                ctx.res.peaks.update(zip(names, values))


def stacked_stats(ctxs, names) -> np.ndarray:
    """(len(names), 4, len(ctxs)): the (max, min, t_max, t_min) of these channels of every
    context (contexts of one channel layout: compute_many)."""
    index = ctxs[0].res._index
    rows = [index[n] for n in names]
    stack = getattr(ctxs[0], "stack", (None,))[0]
    if stack is not None and all(getattr(c, "stack", (None,))[0] is stack for c in ctxs):
        return stack[[c.stack[1] for c in ctxs]][:, rows].transpose(1, 2, 0)
    return np.stack([ctx.res.stats[rows] for ctx in ctxs], axis=-1)


def first_max(columns) -> np.ndarray:
    """Python's max over the columns in turn (a later one wins only if greater, so NaN is
    kept or passed over as max() does), per row; none: max()'s own error."""
    if not columns:
        return max(columns)
    out = columns[0]
    for col in columns[1:]:
        out = np.where(col > out, col, out)
    return out


def first_min(columns) -> np.ndarray:
    """min() as first_max does max()."""
    if not columns:
        return min(columns)
    out = columns[0]
    for col in columns[1:]:
        out = np.where(col < out, col, out)
    return out


def one_of_many(metric, ctx) -> dict:
    """compute() of a metric that has compute_many: its values for the one context (one
    implementation per metric, batched or not)."""
    return {name: values[0] for name, values in metric.compute_many([ctx]).items()}


def absmax_many(st) -> np.ndarray:
    """max(|max|, |min|) of each context's (4, k) stats, as Python's max() takes it."""
    return first_max([np.abs(st[0]), np.abs(st[1])])


def all_columns(metrics=None) -> list:
    """Every Column the registered (or given) metrics declare, optional ones included
    (templates: before suffixes and point labels)."""
    ms = list(METRICS.values()) if metrics is None else metrics
    return [c for m in ms for c in m.columns]


def report_names(metrics=None) -> list:
    """The summary columns `vpbi report` fits and plots when not told which (Column.report):
    a per-point one at mid-span, a per-vehicle one of vehicle 1, in the registry's order."""
    ms = list(METRICS.values()) if metrics is None else metrics
    return [c.name.format(point="midspan") for c in all_columns(ms) if c.report]


def default_names(metrics=None) -> list:
    """The columns of the default metrics for a one-vehicle scenario with the default
    output point."""
    ms = [m for m in METRICS.values() if is_default(m)] if metrics is None else metrics
    return [c.name.format(point="midspan") for c in all_columns(ms)]


# isort: off
# the registry's order is the summary's column order: deck and vehicle peaks first
from . import peaks  # noqa: E402,F401  (each module registers its metrics on import)
from . import indices  # noqa: E402,F401
from . import comfort  # noqa: E402,F401
from . import codes  # noqa: E402,F401
from . import fatigue  # noqa: E402,F401
# isort: on
