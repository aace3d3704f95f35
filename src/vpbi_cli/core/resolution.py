"""Time step and mode count from the physics: what ``solver.dt = "auto"`` and
``bridge.modes = "auto"`` resolve to (docs/theory.md "Resolution by default").

Pure functions: frequencies in, a step or a count out. Units: Hz, s, m, m/s.
"""

from __future__ import annotations

import math

import numpy as np

# Modes are kept up to this multiple of the deck-acceleration cut-off, and up to the
# fastest forcing (mode_cap); the modes beyond answer quasi-statically and are added by the
# static correction.
MODE_FACTOR = 2.0
MIN_MODES = 3
MAX_MODES = 200


def points_per_period(tolerance: float) -> int:
    """Steps per period of the fastest resolved motion: a second-order scheme lengthens a
    period by about (ω Δt)²/12, kept within the tolerance: ω Δt <= √(12 τ), so
    N = ceil(2π / √(12 τ)) (26 steps at τ = 0.5 %)."""
    return int(math.ceil(2 * math.pi / math.sqrt(12.0 * tolerance)))


def mode_cap(f_acc: float, f_forcing: float = 0.0) -> float:
    """Highest natural frequency [Hz] kept by ``bridge.modes = "auto"``: twice the deck-
    acceleration cut-off, or the fastest forcing when that is higher (a mode below it is
    driven dynamically: a row of trucks at 120 km/h on 8 m spans moved the moment 1 % from
    23 to 92 modes; an undamped 1.5 kHz contact plate drives the deck modes near it)."""
    return max(MODE_FACTOR * f_acc, f_forcing)


def vehicle_rates(mass: np.ndarray, damping: np.ndarray, stiffness: np.ndarray) -> np.ndarray:
    """|λ|/2π [Hz] of every root of a vehicle standing on a rigid road, its contact springs
    and dampers included in ``stiffness`` and ``damping``. Oscillatory roots count by their
    natural frequency, real ones by their rate. A contact plate on the pavement's damper has
    a real root near −c_p A/m_c (microseconds) and one near −k_p/c_p (the pavement's own
    relaxation); the caller drops roots far above every forcing (they answer
    quasi-statically, and the dissipative step settles them by design)."""
    return np.abs(vehicle_roots(mass, damping, stiffness)) / (2 * math.pi)


# the start transient must have decayed to this fraction when the vehicle reaches the deck
RUNUP_DECAY = 0.01
MAX_RUNUP = 300.0  # m: an undamped vehicle mode never decays; this much road is the limit


RUNUP_BAND = 50.0  # Hz: the vehicle's own motions (body, axle hop) lie below it


def auto_runup(roots: np.ndarray, speed: float) -> float:
    """Road before the deck [m] for ``approach_length = "auto"``: long enough for the
    slowest decaying of the vehicle's own motions (roots below RUNUP_BAND; faster ones, a
    contact plate or a stiff link, start in balance and follow the road from the first
    metre), σ = min |Re λ| [1/s], to fall to RUNUP_DECAY: L = v ln(1/RUNUP_DECAY) / σ,
    rounded up to a metre, at most MAX_RUNUP (the body of the quarter truck, σ = 1.65 1/s:
    2.8 s, 70 m at 90 km/h; the HS20 preset's 2 %-damped body modes need the 300 m)."""
    roots = roots[np.abs(roots) <= 2 * math.pi * RUNUP_BAND]
    if roots.size == 0:
        return 0.0
    sigma = float(np.abs(roots.real).min())
    if sigma <= 0.0:
        return MAX_RUNUP
    return float(min(math.ceil(abs(speed) * math.log(1.0 / RUNUP_DECAY) / sigma), MAX_RUNUP))


def vehicle_roots(mass: np.ndarray, damping: np.ndarray, stiffness: np.ndarray) -> np.ndarray:
    """Finite roots λ [1/s] of M ẍ + C ẋ + K x = 0 (the state-space pencil)."""
    m, c, k = mass, damping, stiffness
    # a DOF with neither mass nor damping is algebraic: condense it statically (the pencil's
    # double infinite root would come out as noise)
    static = np.flatnonzero(~(m.any(axis=1) | c.any(axis=1)))
    if static.size:
        keep = np.setdiff1d(np.arange(m.shape[0]), static)
        kab = k[np.ix_(keep, static)]
        k = k[np.ix_(keep, keep)] - kab @ np.linalg.solve(k[np.ix_(static, static)], kab.T)
        m, c = m[np.ix_(keep, keep)], c[np.ix_(keep, keep)]
    n = m.shape[0]
    if n == 0:
        return np.zeros(0)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-k, -c]])
    B = np.block([[np.eye(n), np.zeros((n, n))], [np.zeros((n, n)), m]])
    with np.errstate(all="ignore"):
        from scipy.linalg import eig

        ab = eig(A, B, right=False, homogeneous_eigvals=True)
    alpha, beta = ab[0], ab[1]
    finite = np.abs(beta) > 1e-9 * np.abs(alpha)  # massless damped DOFs: infinite roots
    return alpha[finite] / beta[finite]


def road_frequency(speed: float, n_road: float, contact_length: float) -> float:
    """Highest frequency [Hz] the road puts into a contact at ``speed``: v n with n the
    road's highest wavenumber [cycle/m]; a patch of length a averages out wavelengths
    below a/2 (its slope response falls as 1/(π n a)), so n is at most 2/a."""
    if n_road <= 0:
        return 0.0
    if contact_length > 0:
        n_road = min(n_road, 2.0 / contact_length)
    return abs(speed) * n_road


def auto_dt(f_max: float, tolerance: float) -> float:
    """The step [s] that gives ``points_per_period(tolerance)`` steps per period of f_max,
    rounded down to two significant digits (a readable value in the summary)."""
    dt = 1.0 / (points_per_period(tolerance) * f_max)
    e = math.floor(math.log10(dt)) - 1
    return float(f"{math.floor(dt / 10**e) * 10**e:.2g}")  # no rounding noise in the digits
