"""Derived indices (docs/theory.md "Derived indices"):

- static reference: the exact static influence line of the bridge under the vehicle's static
  contact loads, maximised over vehicle positions (point loads P_i at the patch centres);
- DAF = R_dyn,max / R_static,max; IM = DAF - 1 (VBI model comparison, eq. 4.1);
- DLC = (P_d - P_s) / P_s with P_d the peak tyre force, P_s its static value (eq. 4.2):
  ``dlc`` is the largest over the vehicle's axles (a light steer axle often gives it),
  ``dlc_heaviest`` that of the axle with the largest static load (the heaviest-axle DLC).
"""

from __future__ import annotations

import math

import numpy as np

from ..contracts import Column
from . import first_max, one_of_many, register, stacked_stats


def quasi_static_deflection(scenario, x_obs, t) -> np.ndarray:
    """Σ_i P_i δ(x_obs, x_i(t)) [m] at times t [s]: the static loads P_i of the contacts at
    their positions, on the bridge's exact static influence function δ."""
    pos = scenario.contact_positions(np.atleast_1d(t))
    return _deflection_under(scenario.bridge, _static_loads(scenario), x_obs, pos)


def _static_loads(scenario) -> np.ndarray:
    return np.array([c.static_load for c in scenario.vehicle.contacts])


def _deflection_under(bridge, loads, x_obs, pos) -> np.ndarray:
    """Σ_i P_i δ(x_obs, pos[:, i]) [m] for each row of contact positions pos (T, nc)."""
    return (bridge.static_deflection(x_obs, pos) * loads[None, :]).sum(axis=1)


def path_travel(scenario) -> np.ndarray:
    """(nc,) signed distance [m] each load travels over the run, v_i T (a vehicle that
    changes speed: to where it is at T, or where it stopped), rounded to 1e-9 m: with the
    start positions, the loads and the bridge, all that static_reference depends on (it
    samples the run by its fraction, not by time)."""
    if scenario.accelerating:
        end = scenario.contact_positions(np.array([scenario.exit_time]))[0]
        return _rounded_travel(end - scenario.x0s)
    return _rounded_travel(scenario.speeds * scenario.exit_time)


def _rounded_travel(travel):
    """v T [m] rounded as path_travel has it (any array shape: elementwise)."""
    return np.round(travel, 9)


def static_reference(scenario, x_obs, n=4001) -> float:
    """Max over the run of the quasi-static deflection Σ_i P_i δ(x_obs, x_i) [m].

    P_i are the contacts' static loads at their positions x_i(f) = x_i(0) + f d_i along the
    run, f from 0 to 1 and d_i = path_travel (so traffic with several vehicles, directions
    and entry times is covered); δ is the bridge's exact static influence function. The
    grid of f is refined with the fractions at which each load is at x_obs and by a bounded
    scalar maximisation around the best grid point (the deflection influence line is
    smooth, so under several loads its maximum is in general not with a load at x_obs).
    For one vehicle at any speed this is the crawl-speed static maximum. Sampled by the
    fraction of the path, not by time: the same vehicle at another speed (the same start
    and travel) gives the same number to the last bit, so a batch shares it exactly
    (StaticAndDaf._statics) and batch size cannot change it."""
    loads = _static_loads(scenario)
    x0s, travel, bridge = scenario.x0s, path_travel(scenario), scenario.bridge

    def total(f):
        pos = x0s[None, :] + np.asarray(f, dtype=float)[:, None] * travel[None, :]
        return _deflection_under(bridge, loads, x_obs, pos)

    grid = np.linspace(0.0, 1.0, n)
    f_at = (x_obs - x0s) / travel
    fs = np.concatenate([grid, f_at[(f_at >= 0) & (f_at <= 1)]])
    w = total(fs)
    k = int(np.argmax(w))
    best = float(w[k])
    if loads.size > 1:
        # (scipy.optimize, slow to import, only where there is something to search)
        from scipy.optimize import minimize_scalar

        h = grid[1] - grid[0]
        res = minimize_scalar(lambda z: -total([z])[0], bounds=(max(fs[k] - h, 0), fs[k] + h),
                              method="bounded", options={"xatol": 1e-11})
        best = max(best, -float(res.fun))
    return best


class StaticAndDaf:
    """Static mid-span deflection, DAF and IM."""

    name = "daf"
    columns = (
        Column("static_midspan_displacement", "m", "static mid-span deflection",
               "largest mid-span deflection of the same loads crossing at crawl speed "
               "(exact static influence line)", "mm", 1e3),
        Column("daf", "-", "dynamic amplification factor DAF", "max_midspan_displacement / "
               "static_midspan_displacement", report=True),
        Column("im", "-", "impact factor IM", "DAF - 1"),
    )

    def needs(self, ctx):
        return ()

    def compute(self, ctx):
        return one_of_many(self, ctx)

    def _statics(self, ctxs) -> list:
        """The static reference of each context's scenario (shared over the batch)."""
        # the same loads on the same bridge along the same path: the same number, to the
        # last bit (by the loads, not the vehicle: vehicles of equal static loads share it;
        # and by the distance each load travels, not its speed: static_reference depends
        # on the speed only through path_travel). The keys' parts are made for all the
        # contexts at once (one rounding, path_travel's row by row; loads per vehicle).
        scs = [ctx.sc for ctx in ctxs]
        if len({sc.speeds.size for sc in scs}) == 1 and not any(sc.accelerating
                                                                for sc in scs):
            travels = _rounded_travel(np.array([sc.speeds * sc.exit_time for sc in scs]))
        else:
            travels = [path_travel(sc) for sc in scs]  # [m], signed
        loads = {}
        out = []
        for ctx, sc, travel in zip(ctxs, scs, travels):
            if id(sc.vehicle) not in loads:
                loads[id(sc.vehicle)] = _static_loads(sc).tobytes()
            _, x0 = ctx.points[0]
            key = ("static", id(sc.bridge), loads[id(sc.vehicle)], sc.x0s.tobytes(),
                   travel.tobytes(), x0)
            if key not in ctx.shared:
                ctx.shared[key] = static_reference(sc, x0)
            out.append(ctx.shared[key])
        return out

    def compute_many(self, ctxs):
        stat = np.array(self._statics(ctxs))
        peak = stacked_stats(ctxs, [f"{ctxs[0].points[0][0]}_displacement"])[0][0]
        with np.errstate(all="ignore"):
            daf = np.where(stat > 0, peak / np.where(stat > 0, stat, 1.0), math.nan)
        return {"static_midspan_displacement": stat.tolist(), "daf": daf.tolist(),
                "im": (daf - 1.0).tolist()}


class DynamicLoad:
    """Dynamic load coefficients of each vehicle's tyres."""

    name = "dlc"
    columns = (
        Column("dlc", "-", "dynamic load coefficient DLC", "(P_d - P_s)/P_s, the largest "
               "over the vehicle's axles", per="vehicle", report=True),
        Column("dlc_heaviest", "-", "DLC of the heaviest axle", "(P_d - P_s)/P_s of the "
               "axle with the largest static load", per="vehicle"),
    )

    def needs(self, ctx):
        return ()

    def compute(self, ctx):
        return one_of_many(self, ctx)

    def compute_many(self, ctxs):
        # contexts of one layout share the vehicle's structure, not its static loads (a
        # K_p sweep changes the tyres' springs, an axle-mass sweep the loads): the DLC is
        # worked out over the contexts of each set of static tyre loads together
        parts = {}
        for k, ctx in enumerate(ctxs):
            loads = tuple(c.static_tire_load for c in ctx.sc.vehicle.contacts)
            parts.setdefault(loads, []).append(k)
        if len(parts) == 1:
            return self._of_one_load(ctxs)
        out = {}
        for members in parts.values():
            got = self._of_one_load([ctxs[k] for k in members])
            for name, values in got.items():
                column = out.setdefault(name, [math.nan] * len(ctxs))
                for k, v in zip(members, values):
                    column[k] = v
        return out

    def _of_one_load(self, ctxs):
        c0 = ctxs[0]
        veh = c0.sc.vehicle  # (the static tyre loads of every context here)
        out = {}
        for _, sfx, idx in c0.vehicles:
            use = [i for i in idx if veh.contacts[i].static_tire_load > 0
                   and c0.has(f"tire_force_{i}")]
            st = stacked_stats(ctxs, [f"tire_force_{i}" for i in use]) if use else None
            dlc = {i: (st[k][0] - veh.contacts[i].static_tire_load)
                   / veh.contacts[i].static_tire_load for k, i in enumerate(use)}
            nan = [math.nan] * len(ctxs)
            out[f"dlc{sfx}"] = first_max(list(dlc.values())).tolist() if dlc else nan
            heavy = max(dlc, key=lambda i: veh.contacts[i].static_tire_load, default=None)
            out[f"dlc_heaviest{sfx}"] = dlc[heavy].tolist() if heavy is not None else nan
        return out


register(StaticAndDaf())
register(DynamicLoad())
