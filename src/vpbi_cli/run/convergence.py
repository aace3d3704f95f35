"""`vpbi validate --convergence`: a proof a user can run that the case's numbers are
converged. A few grid points (the corners of the grid) are solved at the case's settings and
refined (dt / 4, twice the modes); the relative change of every summary peak is reported
against a tolerance. No files are written."""

from __future__ import annotations

import math

from .columns import find, is_metric
from .plan import Plan
from .solve import solve_items

REFINE_DT = 4  # dt divided by this
REFINE_MODES = 2  # modes multiplied by this (at most MAX_MODES)
MAX_MODES = 200
MAX_POINTS = 8
# quantities that may sit near zero are compared on the scale of what they derive from (any
# change would look large): the minimum tyre force on the maximum, IM = DAF − 1 on the DAF
TIRE_SCALE = {"min_tire_force": "max_tire_force", "im": "daf"}


def corner_points(plan: Plan) -> list[int]:
    """Grid indices of the corners: the first and last point and, per axis, the point with
    that axis at its last value and the others at their first (at most MAX_POINTS)."""
    grid = plan.grid
    picks = [0, grid.size - 1]
    if grid.combine == "product":
        stride = 1
        strides = []
        for ax in reversed(grid.axes):
            strides.append(stride)
            stride *= len(ax.values)
        for ax, st in zip(reversed(grid.axes), strides):
            picks.append((len(ax.values) - 1) * st)
    out = []
    for g in picks:
        if g not in out:
            out.append(g)
    return out[:MAX_POINTS]


def refined_settings(plan: Plan, sets: dict) -> dict:
    """The settings of a grid point with dt / REFINE_DT and REFINE_MODES x the modes."""
    from ..study.build import point_case, resolve_auto

    case = resolve_auto(point_case(plan.base_raw, sets, str(plan.loaded.path)),
                        plan.loaded.base_dir, {})
    from ..study.build import bridge_from

    probe = bridge_from(case.model_copy(update={"bridge": case.bridge.model_copy(
        update={"modes": 1})}), plan.loaded.base_dir)
    top = min(MAX_MODES, probe.max_modes)  # an FE model has as many modes as DOFs
    modes = min(case.bridge.modes * REFINE_MODES, MAX_MODES, top)
    return {**sets, "solver.dt": case.solver.dt / REFINE_DT, "bridge.modes": modes}


def relative_change(name: str, coarse: dict, fine: dict) -> float:
    a, b = coarse.get(name), fine.get(name)
    if not (isinstance(a, float) and isinstance(b, float)) or math.isnan(b):
        return float("nan")
    scale = abs(fine.get(TIRE_SCALE[name], b)) if name in TIRE_SCALE else abs(b)
    if scale == 0.0:
        return 0.0 if a == b else float("inf")
    return abs(a - b) / scale


def check(plan: Plan, tolerance: float) -> dict:
    """Solve the corner points at the case's settings and refined; returns a JSON-ready
    report: per point the settings and the relative change of every peak column."""
    base_dir, file = str(plan.loaded.base_dir), str(plan.loaded.path)
    points = []
    worst = 0.0
    for g in corner_points(plan):
        cols, sets = plan.grid.point(g)
        fine_sets = refined_settings(plan, sets)
        (coarse,), _ = solve_items([(g, 0, cols, sets)], _summary_only(plan.base_raw),
                                   base_dir, file)
        (fine,), _ = solve_items([(g, 0, cols, fine_sets)], _summary_only(plan.base_raw),
                                 base_dir, file)
        changes = {}
        for name in coarse:
            if not is_metric(name) or not find(name).converges:
                continue  # a category, or the time of a peak
            ch = relative_change(name, coarse, fine)
            if not math.isnan(ch):
                changes[name] = ch
        bad = {k: v for k, v in changes.items() if v > tolerance}
        worst = max([worst, *changes.values()])
        points.append({"grid_point": g, "axes": cols, "status": [coarse["status"],
                                                                 fine["status"]],
                       "refined": {"solver.dt": fine_sets["solver.dt"],
                                   "bridge.modes": fine_sets["bridge.modes"]},
                       "changes": changes, "beyond_tolerance": sorted(bad)})
    converged = all(not p["beyond_tolerance"] and p["status"] == ["ok", "ok"]
                    for p in points)
    return {"tolerance": tolerance, "refinement": f"dt / {REFINE_DT}, modes x {REFINE_MODES}",
            "points": points, "worst_change": worst, "converged": converged}


def _summary_only(raw: dict) -> dict:
    out = dict(raw)
    out["output"] = {**raw.get("output", {}), "histories": False}
    return out
