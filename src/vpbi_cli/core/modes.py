"""The simply supported Euler-Bernoulli beam in closed form: φ_n = sin(nπx/L).

It implements core/contracts.ModalModel (the one statement of what the solver asks of a
bridge: ω, modal masses, damping ratios, patch-averaged shapes and their derivatives along
the moving patch, output-point rows, the exact static influence) and AutoModes; its shapes
and static influence lines are also evaluated inside the kernel (``closed_form = True``), so
it needs no per-step tables. Displacements are positive downward, x = 0 at the entry
support, moment sagging positive: M = -EI w'' (docs/theory.md conventions).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from .contracts import register_bridge


REANCHOR = 32  # steps between direct evaluations of the patch ends' sin and cos
# k₁a below which a patch's ends are evaluated at every step: its average divides their
# difference by k_n a, which would magnify the rotation's rounding (1e-16 a step) past the
# direct formula's own (a 1 cm patch on a 30 m span: 3e-12 of the peak at 1e-3)
TINY_PATCH = 1e-3


@njit(cache=True, inline="always")
def _ends_trig(k, xi, a, k1, dlt, tr, l):
    """sin and cos of k₁ x at the patch ends x ∓ a/2 (a = 0: at x) at step k ≥ 1 of patch
    (or lane) l into tr[0:4, l], dlt[:, l] = cos δ, sin δ of the angle δ = k₁ v Δt a step
    moves them by: evaluated every REANCHOR steps (from step 1) and rotated by δ in
    between (four trig calls per step cost as much as the rest of the shape update; the
    rotation's rounding grows by ~1e-16 a step and is reset at each anchor; a patch with
    k₁a < TINY_PATCH is evaluated at every step)."""
    if (k - 1) % REANCHOR == 0 or (a > 0.0 and k1 * a < TINY_PATCH):
        tr[0, l] = np.sin(k1 * (xi - 0.5 * a))
        tr[1, l] = np.cos(k1 * (xi - 0.5 * a))
        tr[2, l] = np.sin(k1 * (xi + 0.5 * a))
        tr[3, l] = np.cos(k1 * (xi + 0.5 * a))
    else:
        cd = dlt[0, l]
        sd = dlt[1, l]
        s1 = tr[0, l]
        tr[0, l] = s1 * cd + tr[1, l] * sd
        tr[1, l] = tr[1, l] * cd - s1 * sd
        s2 = tr[2, l]
        tr[2, l] = s2 * cd + tr[3, l] * sd
        tr[3, l] = tr[3, l] * cd - s2 * sd


@njit(cache=True, inline="always")
def _sine_patch_at(x, a, L, nb, phi, dphi, d2phi, s1, s2, need2):
    """Closed-form patch average of sin(nπx/L) over [x - a/2, x + a/2] ∩ [0, L] (a = 0:
    point value) and s1·d/dx, s2·d²/dx² of it, written into phi, dphi, d2phi (N,).

    The Chebyshev recurrence sin((n+1)t) = 2 cos t sin(n t) - sin((n-1)t) needs only four
    trig calls whatever the mode count. The ends of the patch that are clipped by the deck
    do not move with x, so their terms drop out of the derivatives. Used by the array
    version below; the kernels take the trig values from _ends_trig (_sine_patch_ends)."""
    if _patch_off(x, a, L, nb, phi, dphi, d2phi):
        return
    k1 = np.pi / L
    if a <= 0.0:
        s = np.sin(k1 * x)
        c = np.cos(k1 * x)
        _sine_patch_trig(x, a, L, nb, phi, dphi, d2phi, s1, s2, need2, s, c, s, c)
        return
    lo = max(x - 0.5 * a, 0.0)
    hi = min(x + 0.5 * a, L)
    _sine_patch_trig(x, a, L, nb, phi, dphi, d2phi, s1, s2, need2, np.sin(k1 * lo),
                     np.cos(k1 * lo), np.sin(k1 * hi), np.cos(k1 * hi))


@njit(cache=True, inline="always")
def _sine_patch_ends(x, a, L, nb, phi, dphi, d2phi, s1, s2, need2, tr, i, sL, cL):
    """_sine_patch_at with the sin and cos of k₁ = π/L times the patch ends x ∓ a/2 (x for
    a point) from tr[0:4, i] (_ends_trig); an end clipped by a support takes the support's:
    (0, 1) at x = 0, (sL, cL) = (sin k₁L, cos k₁L) at x = L. The same numbers as
    _sine_patch_at at _ends_trig's anchor steps."""
    if _patch_off(x, a, L, nb, phi, dphi, d2phi):
        return
    if a <= 0.0:
        _sine_patch_trig(x, a, L, nb, phi, dphi, d2phi, s1, s2, need2, tr[0, i], tr[1, i],
                         tr[0, i], tr[1, i])
        return
    lo_in = x - 0.5 * a > 0.0
    hi_in = x + 0.5 * a < L
    _sine_patch_trig(x, a, L, nb, phi, dphi, d2phi, s1, s2, need2,
                     tr[0, i] if lo_in else 0.0, tr[1, i] if lo_in else 1.0,
                     tr[2, i] if hi_in else sL, tr[3, i] if hi_in else cL)


@njit(cache=True, inline="always")
def _patch_off(x, a, L, nb, phi, dphi, d2phi):
    """Zero phi, dphi, d2phi; True where the patch (the point, a = 0) misses the deck."""
    for n in range(nb):
        phi[n] = 0.0
        dphi[n] = 0.0
        d2phi[n] = 0.0
    if a <= 0.0:
        return x < 0.0 or x > L
    return max(x - 0.5 * a, 0.0) >= min(x + 0.5 * a, L)


@njit(cache=True, inline="always")
def _sine_patch_trig(x, a, L, nb, phi, dphi, d2phi, s1, s2, need2, sl, cl, sh, ch):
    """The recurrences of _sine_patch_at from sin, cos of k₁ times the clipped ends (sl, cl
    at the lower, sh, ch at the upper; both at x for a point, a = 0)."""
    k1 = np.pi / L
    if a <= 0.0:
        s_prev, s_cur, c_prev, c_cur = 0.0, sl, 1.0, cl
        for n in range(nb):
            k = k1 * (n + 1)
            phi[n] = s_cur
            dphi[n] = s1 * k * c_cur
            if need2:
                d2phi[n] = -s2 * k * k * s_cur
            s_prev, s_cur = s_cur, 2.0 * cl * s_cur - s_prev
            c_prev, c_cur = c_cur, 2.0 * cl * c_cur - c_prev
        return
    in_lo = 1.0 if x - 0.5 * a > 0.0 else 0.0
    in_hi = 1.0 if x + 0.5 * a < L else 0.0
    sl_prev, sl_cur, cl_prev, cl_cur = 0.0, sl, 1.0, cl
    sh_prev, sh_cur, ch_prev, ch_cur = 0.0, sh, 1.0, ch
    inv_a = 1.0 / a
    for n in range(nb):
        k = k1 * (n + 1)
        phi[n] = (cl_cur - ch_cur) * inv_a / k
        dphi[n] = s1 * (sh_cur - sl_cur) * inv_a
        if need2:
            d2phi[n] = s2 * k * (in_hi * ch_cur - in_lo * cl_cur) * inv_a
        sl_prev, sl_cur = sl_cur, 2.0 * cl * sl_cur - sl_prev
        cl_prev, cl_cur = cl_cur, 2.0 * cl * cl_cur - cl_prev
        sh_prev, sh_cur = sh_cur, 2.0 * ch * sh_cur - sh_prev
        ch_prev, ch_cur = ch_cur, 2.0 * ch * ch_cur - ch_prev


@njit(cache=True, inline="always")
def _ss_antiderivatives(xi, xp, L, EI):
    """(∫_0^ξ W ds, ∫_0^ξ M ds) of the static influence lines of a simply supported beam at
    x_p, for 0 <= ξ <= L: W(ξ) [m/N] the deflection at x_p under a unit load at ξ, M(ξ)
    [N m/N] the sagging moment there.
        ξ <= x_p:  W = ξ (L - x_p)(2 L x_p - x_p² - ξ²) / (6 EI L),  M = ξ (L - x_p) / L
        ξ >= x_p:  W = x_p (L - ξ)(2 L ξ - ξ² - x_p²) / (6 EI L),  M = x_p (L - ξ) / L"""
    c = 1.0 / (6.0 * EI * L)
    if xi <= xp:
        iw = c * (L - xp) * ((2.0 * L * xp - xp * xp) * 0.5 * xi * xi - 0.25 * xi**4)
        im = (L - xp) * xi * xi / (2.0 * L)
        return iw, im
    iw = c * (L - xp) * ((2.0 * L * xp - xp * xp) * 0.5 * xp * xp - 0.25 * xp**4)
    im = (L - xp) * xp * xp / (2.0 * L)

    def g(z):
        return L * L * z * z - L * z**3 + 0.25 * z**4 - L * xp * xp * z + 0.5 * xp * xp * z * z

    iw += c * xp * (g(xi) - g(xp))
    im += xp / L * (L * (xi - xp) - 0.5 * (xi * xi - xp * xp))
    return iw, im


@njit(cache=True, inline="always")
def _ss_static_patch_at(x, a, L, EI, xp):
    """(w, m): exact static deflection [m/N] and sagging moment [N m/N] at x_p of a simply
    supported beam under a unit load spread over [x - a/2, x + a/2] (the part on the deck
    carries its share, as in _sine_patch_at); a = 0 is a point load at x."""
    if xp < 0.0 or xp > L:
        return 0.0, 0.0
    if a <= 0.0:
        if x < 0.0 or x > L:
            return 0.0, 0.0
        lo, hi = min(x, xp), max(x, xp)
        w = lo * (L - hi) * (2.0 * L * hi - hi * hi - lo * lo) / (6.0 * EI * L)
        return w, lo * (L - hi) / L
    lo = max(x - 0.5 * a, 0.0)
    hi = min(x + 0.5 * a, L)
    if lo >= hi:
        return 0.0, 0.0
    w1, m1 = _ss_antiderivatives(lo, xp, L, EI)
    w2, m2 = _ss_antiderivatives(hi, xp, L, EI)
    return (w2 - w1) / a, (m2 - m1) / a


@njit(cache=True)
def _ss_static_patch(xc, a, L, EI, xp, w, m):
    for t in range(xc.shape[0]):
        for p in range(xp.shape[0]):
            w[t, p], m[t, p] = _ss_static_patch_at(xc[t], a, L, EI, xp[p])


def _sine_patch(xc, a, L, n_modes, phi, dphi, d2phi, s1_, s2_):
    """Array version of _sine_patch_at over the samples xc (rows of phi, dphi, d2phi)."""
    for t in prange(xc.shape[0]):
        _sine_patch_at(xc[t], a, L, n_modes, phi[t], dphi[t], d2phi[t], s1_, s2_, True)


# serial version for short inputs (thread start-up dominates), parallel for long ones
_sine_patch_serial = njit(cache=True)(_sine_patch)
_sine_patch_parallel = njit(cache=True, parallel=True)(_sine_patch)


@dataclass(frozen=True)
class SimplySupportedBeam:
    """Simply supported Euler-Bernoulli beam, closed-form modes phi_n = sin(n pi x / L).

    span [m], flexural_rigidity EI [N m^2], mass_per_length m̄ [kg/m], damping_ratio ζ [-].
    ω_n = (nπ/L)² √(EI/m̄), M_n = m̄ L / 2.
    """

    span: float
    flexural_rigidity: float
    mass_per_length: float
    n_modes: int = 10
    damping_ratio: float = 0.02

    def __post_init__(self):
        if not (self.span > 0 and self.flexural_rigidity > 0 and self.mass_per_length > 0):
            raise ValueError("span, flexural_rigidity and mass_per_length must be positive")
        if self.n_modes < 1:
            raise ValueError("n_modes must be >= 1")

    @property
    def length(self) -> float:
        return float(self.span)

    @functools.cached_property
    def wavenumbers(self) -> np.ndarray:
        return np.arange(1, self.n_modes + 1) * np.pi / self.span

    @functools.cached_property
    def omega(self) -> np.ndarray:
        return self.wavenumbers**2 * np.sqrt(self.flexural_rigidity / self.mass_per_length)

    @functools.cached_property
    def modal_mass(self) -> np.ndarray:
        return np.full(self.n_modes, 0.5 * self.mass_per_length * self.span)

    @functools.cached_property
    def damping_ratios(self) -> np.ndarray:
        return np.full(self.n_modes, float(self.damping_ratio))

    def patch_average(self, xc, a: float):
        xc = np.ascontiguousarray(xc, dtype=np.float64)
        out = [np.empty((xc.size, self.n_modes)) for _ in range(3)]
        self.patch_average_into(xc, a, *out)
        return tuple(out)

    def patch_average_into(self, xc, a, phi, dphi, d2phi, scale1=1.0, scale2=1.0):
        """Write phi, scale1·dphi, scale2·d2phi into given (T, >= N) arrays (no temporaries;
        the batch builder passes views of its per-step arrays with scale = v, v²)."""
        xc = np.ascontiguousarray(xc, dtype=np.float64)
        kernel = _sine_patch_parallel if xc.size > 4096 else _sine_patch_serial
        kernel(xc, float(a), float(self.span), int(self.n_modes), phi, dphi, d2phi,
               float(scale1), float(scale2))

    def static_patch_into(self, xc, a, x_obs, w, m):
        """Exact static deflection and moment at x_obs per unit patch load (module docstring);
        the kernel evaluates the same closed form in place (no tables)."""
        _ss_static_patch(np.ascontiguousarray(xc, dtype=np.float64), float(a),
                         float(self.span), float(self.flexural_rigidity),
                         np.ascontiguousarray(x_obs, dtype=np.float64), w, m)

    def shape(self, x) -> np.ndarray:
        x = np.atleast_1d(np.asarray(x, dtype=float))
        inside = (x >= 0) & (x <= self.span)
        return np.sin(np.outer(x, self.wavenumbers)) * inside[:, None]

    def moment_shape(self, x) -> np.ndarray:
        # M = -EI w'' = EI Σ (nπ/L)² sin(nπx/L) q_n  (sagging positive, w downward)
        return self.flexural_rigidity * self.shape(x) * self.wavenumbers[None, :] ** 2

    def static_deflection(self, x_obs, x_load) -> np.ndarray:
        """Exact deflection at x_obs per unit point load at x_load [m/N] (broadcasting).

        For a ≤ b (a = smaller of the two positions, b = larger):
        w = P a (L - b) (2 L b - b² - a²) / (6 EI L).  At x_obs = L/2 and x ≤ L/2 this is
        P x (3L² - 4x²) / (48 EI).
        """
        L, EI = self.span, self.flexural_rigidity
        xo = np.asarray(x_obs, dtype=float)
        xl = np.asarray(x_load, dtype=float)
        a_ = np.minimum(xo, xl)
        b_ = np.maximum(xo, xl)
        w = a_ * (L - b_) * (2 * L * b_ - b_**2 - a_**2) / (6 * EI * L)
        on = (xl >= 0) & (xl <= L) & (xo >= 0) & (xo <= L)
        return np.where(on, w, 0.0)

    @property
    def supports(self) -> np.ndarray:
        """Support positions [m]: the two ends."""
        return np.array([0.0, float(self.span)])

    def default_output_points(self) -> np.ndarray:
        return np.array([0.5 * self.span])

    def output_labels(self) -> tuple:
        return ("midspan",)

    def count_modes_below(self, omega_cap: float) -> int:
        """Modes with ω_n ≤ omega_cap: ω_n = n² ω_1, so n = ⌊√(omega_cap / ω_1)⌋."""
        return int(np.floor(np.sqrt(omega_cap / self.omega[0]) * (1 + 1e-12)))

    @property
    def max_modes(self) -> int:
        """The modes this model can give (a closed form has as many as asked)."""
        return 10**9

    # the kernel evaluates sin(nπx/L) and the static influence lines itself (no tables)
    closed_form = True


@register_bridge("simply_supported")
def simply_supported(b):
    """From [bridge]: span [m], ei() [N m²], mass_per_length [kg/m], modes, damping_ratio;
    a span with damage zones is a one-span FE beam (core/fe_beam.py), the closed form has
    uniform EI."""
    if b.damage_zones():
        from .fe_beam import fe_beam

        return fe_beam(b, [b.span])
    return SimplySupportedBeam(b.span, b.ei(), b.mass_per_length, b.modes, b.damping_ratio)
