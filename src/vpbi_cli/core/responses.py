"""Peak responses and derived indices (PHYSICS.md "Responses").

- static reference: the exact static influence line of the bridge under the vehicle's static
  contact loads, maximised over vehicle positions (point loads P_i at the patch centres);
- DAF = R_dyn,max / R_static,max; IM = DAF - 1 (seed 002 eq. 4.1);
- DLC = (P_d - P_s) / P_s with P_d the peak tyre force, P_s its static value (eq. 4.2);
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
}


def static_reference(bridge, contacts, x_obs, x_lead_min, x_lead_max, n=801) -> float:
    """Max over leading-contact positions of Σ_i P_i δ(x_obs, x_lead - offset_i) [m].

    Grid search (plus the positions that put each load exactly at x_obs, where influence
    lines of other quantities have kinks), refined by a bounded scalar maximisation around the
    best grid point: the deflection influence line is smooth, so its maximum under several
    loads is in general not with a load at x_obs.
    """
    from scipy.optimize import minimize_scalar

    offs = np.array([c.offset for c in contacts])
    loads = np.array([c.static_load for c in contacts])

    def total(lead):
        pos = np.atleast_1d(lead)[:, None] - offs[None, :]
        return (bridge.static_deflection(x_obs, pos) * loads[None, :]).sum(axis=1)

    grid = np.linspace(x_lead_min, x_lead_max, n)
    lead = np.concatenate([grid, x_obs + offs])
    w = total(lead)
    k = int(np.argmax(w))
    best = float(w[k])
    if len(contacts) > 1:
        h = grid[1] - grid[0]
        res = minimize_scalar(lambda z: -total(z)[0], bounds=(lead[k] - h, lead[k] + h),
                              method="bounded", options={"xatol": 1e-9})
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
    L = scenario.bridge.length
    peaks["static_midspan_displacement"] = static_reference(
        scenario.bridge, veh.contacts, float(xp[0]), 0.0, L + veh.length)
    result.peaks = peaks
    if not result.ok:
        return
    d = result.stat(f"{lab0}_displacement")
    peaks["max_midspan_displacement"] = float(d[0])
    peaks["t_max_midspan_displacement"] = float(d[2])
    peaks["max_midspan_acceleration"] = _absmax(result.stat(f"{lab0}_acceleration"))
    peaks["max_midspan_moment"] = float(result.stat(f"{lab0}_moment")[0])
    peaks["max_body_displacement"] = float(result.stat("body_displacement")[0])
    peaks["max_body_acceleration"] = _absmax(result.stat("body_acceleration"))
    tf = [n for n in result.channels if n.startswith("tire_force_")]
    peaks["max_tire_force"] = max(float(result.stat(n)[0]) for n in tf)
    peaks["min_tire_force"] = min(float(result.stat(n)[1]) for n in tf)
    peaks["max_pavement_force"] = max(
        float(result.stat(f"contact_force_{i}")[0]) for i in range(veh.n_contacts))
    pd = [n for n in result.channels if n.startswith("pavement_deformation_")]
    if pd:
        peaks["max_pavement_deformation"] = max(float(result.stat(n)[0]) for n in pd)
    stat = peaks["static_midspan_displacement"]
    peaks["daf"] = peaks["max_midspan_displacement"] / stat if stat > 0 else float("nan")
    peaks["im"] = peaks["daf"] - 1.0
    dlc = []
    for i, c in enumerate(veh.contacts):
        ps = c.static_tire_load
        if ps > 0 and f"tire_force_{i}" in result.channels:
            dlc.append((float(result.stat(f"tire_force_{i}")[0]) - ps) / ps)
    peaks["dlc"] = max(dlc) if dlc else float("nan")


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
