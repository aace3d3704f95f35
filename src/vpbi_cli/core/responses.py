"""Peak responses and derived indices (docs/theory.md "Derived indices").

- static reference: the exact static influence line of the bridge under the vehicle's static
  contact loads, maximised over vehicle positions (point loads P_i at the patch centres);
- DAF = R_dyn,max / R_static,max; IM = DAF - 1 (seed 002 eq. 4.1);
- DLC = (P_d - P_s) / P_s with P_d the peak tyre force, P_s its static value (eq. 4.2):
  ``dlc`` is the largest over the vehicle's axles (a light steer axle often gives it),
  ``dlc_heaviest`` that of the axle with the largest static load (seed 002 uses the rear,
  heaviest axle);
- Dieckmann comfort index K from the dominant frequency f [Hz] and amplitude D [mm]:
  K = D f² (f < 5 Hz), D f (5-40 Hz), 200 D (f > 40 Hz) (seed 004).
"""

from __future__ import annotations

import numpy as np

PEAK_UNITS = {
    "max_midspan_displacement": "m",
    "t_max_midspan_displacement": "s",
    "max_midspan_acceleration": "m/s^2",
    "max_midspan_moment": "N m",
    "max_body_displacement": "m",
    "max_body_acceleration": "m/s^2",
    "max_tire_force": "N",
    "min_tire_force": "N",
    "max_pavement_force": "N",
    "max_pavement_deformation": "m",
    "static_midspan_displacement": "m",
    "daf": "-",
    "im": "-",
    "dlc": "-",
    "dlc_heaviest": "-",
    "contact_loss_time": "s",
}


def static_reference(scenario, x_obs, n=4001) -> float:
    """Max over the run of the quasi-static deflection Σ_i P_i δ(x_obs, x_i(t)) [m].

    P_i are the contacts' static loads at their actual positions x_i(t) (so traffic with
    several vehicles, directions and entry times is covered); δ is the bridge's exact static
    influence function. The time grid is refined with the instants at which each load is at
    x_obs and by a bounded scalar maximisation around the best grid point (the deflection
    influence line is smooth, so under several loads its maximum is in general not with a
    load at x_obs). For one vehicle at any speed this is the crawl-speed static maximum.
    """
    from scipy.optimize import minimize_scalar

    contacts = scenario.vehicle.contacts
    loads = np.array([c.static_load for c in contacts])
    x0s, vs = scenario.x0s, scenario.speeds
    T = scenario.exit_time

    def total(t):
        pos = x0s[None, :] + np.atleast_1d(t)[:, None] * vs[None, :]
        return (scenario.bridge.static_deflection(x_obs, pos) * loads[None, :]).sum(axis=1)

    grid = np.linspace(0.0, T, n)
    t_at = (x_obs - x0s) / vs
    ts = np.concatenate([grid, t_at[(t_at >= 0) & (t_at <= T)]])
    w = total(ts)
    k = int(np.argmax(w))
    best = float(w[k])
    if len(contacts) > 1:
        h = grid[1] - grid[0]
        res = minimize_scalar(lambda z: -total(z)[0], bounds=(max(ts[k] - h, 0), ts[k] + h),
                              method="bounded", options={"xatol": 1e-10 * max(T, 1.0)})
        best = max(best, -float(res.fun))
    return best


def _absmax(st):
    return float(max(abs(st[0]), abs(st[1])))


def add_peaks(scenario, result) -> None:
    """Fill ``result.peaks`` (names and units in PEAK_UNITS); NaN where not applicable."""
    peaks = {k: float("nan") for k in PEAK_UNITS}
    veh = scenario.vehicle
    xp, labels = scenario.points()
    lab0 = labels[0]
    peaks["static_midspan_displacement"] = static_reference(scenario, float(xp[0]))
    groups = veh.groups or ((1, tuple(range(veh.n_contacts))),)
    for k, _ in groups[1:]:  # same columns for failed scenarios (NaN)
        for base in ("max_body_displacement", "max_body_acceleration", "max_tire_force",
                     "min_tire_force", "max_pavement_force", "max_pavement_deformation", "dlc",
                     "dlc_heaviest", "contact_loss_time"):
            peaks[f"{base}_v{k}"] = float("nan")
    for lab in labels[1:]:
        peaks[f"max_{lab}_displacement"] = peaks[f"max_{lab}_acceleration"] = float("nan")
    result.peaks = peaks
    if not result.ok:
        return
    d = result.stat(f"{lab0}_displacement")
    peaks["max_midspan_displacement"] = float(d[0])
    peaks["t_max_midspan_displacement"] = float(d[2])
    peaks["max_midspan_acceleration"] = _absmax(result.stat(f"{lab0}_acceleration"))
    peaks["max_midspan_moment"] = float(result.stat(f"{lab0}_moment")[0])
    for k, idx in groups:
        _vehicle_peaks(peaks, result, veh, k, idx)
    stat = peaks["static_midspan_displacement"]
    peaks["daf"] = peaks["max_midspan_displacement"] / stat if stat > 0 else float("nan")
    peaks["im"] = peaks["daf"] - 1.0
    for lab in labels[1:]:  # further output points (other spans' middles)
        peaks[f"max_{lab}_displacement"] = float(result.stat(f"{lab}_displacement")[0])
        peaks[f"max_{lab}_acceleration"] = _absmax(result.stat(f"{lab}_acceleration"))


def _vehicle_peaks(peaks, result, veh, k, idx):
    """Peaks of vehicle k (contacts idx); vehicle 1 unsuffixed, others with _v{k}."""
    sfx = "" if k == 1 else f"_v{k}"
    ch = result.channels
    peaks[f"max_body_displacement{sfx}"] = float(result.stat(f"body_displacement{sfx}")[0])
    peaks[f"max_body_acceleration{sfx}"] = _absmax(result.stat(f"body_acceleration{sfx}"))
    tf = [f"tire_force_{i}" for i in idx if f"tire_force_{i}" in ch]
    peaks[f"max_tire_force{sfx}"] = max(float(result.stat(n)[0]) for n in tf)
    peaks[f"min_tire_force{sfx}"] = min(float(result.stat(n)[1]) for n in tf)
    peaks[f"max_pavement_force{sfx}"] = max(float(result.stat(f"contact_force_{i}")[0])
                                            for i in idx)
    pd = [f"pavement_deformation_{i}" for i in idx if f"pavement_deformation_{i}" in ch]
    peaks[f"max_pavement_deformation{sfx}"] = (max(float(result.stat(n)[0]) for n in pd)
                                               if pd else float("nan"))
    dlc = {}
    for i in idx:
        ps = veh.contacts[i].static_tire_load
        if ps > 0 and f"tire_force_{i}" in ch:
            dlc[i] = (float(result.stat(f"tire_force_{i}")[0]) - ps) / ps
    peaks[f"dlc{sfx}"] = max(dlc.values()) if dlc else float("nan")
    heavy = max(dlc, key=lambda i: veh.contacts[i].static_tire_load, default=None)
    peaks[f"dlc_heaviest{sfx}"] = dlc[heavy] if heavy is not None else float("nan")
    # total time its tyres spent off the road while on the deck (one-way contact)
    air = result.airborne
    peaks[f"contact_loss_time{sfx}"] = (float(sum(air[i] for i in idx)) if air is not None
                                        else float("nan"))


def dieckmann_index(freq_hz: float, amplitude_mm: float) -> float:
    """Dieckmann K: D f² below 5 Hz, D f from 5 to 40 Hz, 200 D above 40 Hz."""
    f, D = float(freq_hz), abs(float(amplitude_mm))
    if f < 5.0:
        return D * f * f
    if f <= 40.0:
        return D * f
    return 200.0 * D


def dominant_frequency(t, y) -> tuple[float, float]:
    """(f [Hz], amplitude) of the largest FFT peak of y(t) about its mean (uniform t)."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float) - np.mean(y)
    if t.size < 4:
        return float("nan"), float("nan")
    dt = t[1] - t[0]
    spec = np.abs(np.fft.rfft(y * np.hanning(y.size)))
    freqs = np.fft.rfftfreq(y.size, dt)
    k = int(np.argmax(spec[1:]) + 1)
    return float(freqs[k]), float(np.max(np.abs(y)))
