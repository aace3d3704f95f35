"""Where a contact is, and how fast it moves, under a constant acceleration that starts at a
given time (docs/theory.md "Variable speed"). Pure numpy; the kernels evaluate the same
formulas step by step (newmark._moving).

A contact starts at x0 [m] with signed speed v0 [m/s] (+ along +x) and keeps it until
t_a [s]; from then on its signed acceleration a [m/s²] (a v0 < 0: it brakes) acts until the
speed reaches zero at t_s = t_a + |v0 / a| (a v0 > 0, or a = 0: never, t_s = inf). A
vehicle that stops stays where it stopped: it does not reverse.

    t_e = min(t, t_s),  τ = max(t_e − t_a, 0)
    x(t) = x0 + v0 t_e + a τ² / 2
    v(t) = v0 + a τ  (t < t_s),   0 after
    ẍ(t) = a  (t_a ≤ t < t_s),    0 otherwise
"""

from __future__ import annotations

import math

import numpy as np

# After the last vehicle has stopped on the deck the run goes on this long [s] (then the
# solver's free_vibration): the stopped vehicle's response settles towards the static one
# over at least two periods of a 1 Hz body bounce and many of the deck's modes.
STOPPED_RECORD = 2.0


def stop_time(v0, a, t_a):
    """t_s [s]: when the speed reaches zero (inf where it never does); arrays or scalars."""
    v0, a, t_a = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (v0, a, t_a)))
    with np.errstate(divide="ignore", invalid="ignore"):
        braking = (a * v0) < 0.0
        return np.where(braking, t_a + np.abs(v0) / np.where(braking, np.abs(a), 1.0),
                        np.inf)


def positions(x0, v0, a, t_a, t_s, t):
    """(T, nc) centres [m] at times t (T,) of contacts x0, v0, a, t_a, t_s (nc,)."""
    t = np.asarray(t, dtype=float)[:, None]
    te = np.minimum(t, t_s[None, :])
    tau = np.maximum(te - t_a[None, :], 0.0)
    return x0[None, :] + v0[None, :] * te + 0.5 * a[None, :] * tau * tau


def velocities(v0, a, t_a, t_s, t):
    """(T, nc) signed speeds [m/s] at times t (T,)."""
    t = np.asarray(t, dtype=float)[:, None]
    tau = np.maximum(t - t_a[None, :], 0.0)
    return np.where(t < t_s[None, :], v0[None, :] + a[None, :] * tau, 0.0)


def accelerations(a, t_a, t_s, t):
    """(T, nc) signed accelerations [m/s²] at times t (T,)."""
    t = np.asarray(t, dtype=float)[:, None]
    on = (t >= t_a[None, :]) & (t < t_s[None, :])
    return np.where(on, a[None, :], 0.0)


def time_to_travel(v0: float, a: float, t_a: float, d: float) -> float:
    """When a contact (speed |v0|, acceleration a along its travel from t_a) has travelled
    d >= 0 [m]; inf where it stops first. The root of |v0| τ + a τ²/2 = d − |v0| t_a is
    taken in the form 2 D / (|v0| + √(v0² + 2 a D)), which holds as a → 0."""
    s0 = abs(v0)
    if d <= s0 * t_a or a == 0.0:
        return d / s0
    rest = d - s0 * t_a
    disc = s0 * s0 + 2.0 * a * rest
    if disc < 0.0:
        return math.inf  # it stops before
    return t_a + 2.0 * rest / (s0 + math.sqrt(disc))


def top_speed(v0: float, a: float, d: float) -> float:
    """The highest speed [m/s] over a travel of d [m] after the acceleration starts: v0 when
    braking, √(v0² + 2 a d) when speeding up."""
    if a <= 0.0 or d <= 0.0:
        return abs(v0)
    return math.sqrt(v0 * v0 + 2.0 * a * d)
