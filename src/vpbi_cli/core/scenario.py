"""A scenario and what can be said of it before it is solved: its kinematics
(docs/theory.md "Start and end"), output points, kernel channels and the deck-acceleration
cut-off. No compiled code here: planning and checking a case (`vpbi validate`) never loads
the kernels (core/solver.py solves).

Kinematics: at t = 0 the front of the leading patch is at x = -approach_length, so the
leading contact point is at x0 = -approach - a0/2; contact i is ``offset_i`` behind it,
x_i(t) = x0 + v t - offset_i (v > 0, travel in +x). A vehicle may speed up or brake at a
constant rate from a given point on (core/kinematics.py). The run ends when the rear of the
last patch has left the deck, or when the last vehicle has stopped plus
kinematics.STOPPED_RECORD, then ``free_vibration`` seconds.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from . import kinematics
from .roughness import Profile
from .vehicles import Vehicle


@dataclass(frozen=True)
class Scenario:
    """One grid point. Units SI: speed [m/s], dt [s], lengths [m]."""

    bridge: object
    vehicle: Vehicle
    speed: float
    profile: Profile | None = None
    dt: float = 1e-3
    gamma: float = 0.5
    beta: float = 0.25
    alpha_m: float = 0.0  # generalized-α weights (newmark.generalized_alpha); 0, 0: Newmark
    alpha_f: float = 0.0
    approach_length: float = 0.0
    free_vibration: float = 0.0
    output_points: tuple | None = None
    output_labels: tuple | None = None
    record_history: bool = True
    decimate: int = 1
    contact_x0: tuple | None = None  # m, per-contact centre at t = 0 (traffic); else derived
    contact_speed: tuple | None = None  # m/s, per-contact signed speed (traffic)
    acceleration: float = 0.0  # m/s² along the travel (negative: braking), constant from
    brake_at: float = 0.0  # m along the deck: where the front of the leading patch is then
    contact_accel: tuple | None = None  # m/s², per-contact signed acceleration (traffic)
    contact_accel_time: tuple | None = None  # s, per contact: when its acceleration starts
    static_correction: bool = True  # add the quasi-static share of the modes left out to
    # deflection and moment (docs/theory.md "Static correction"); False: the modal sum alone
    metrics: tuple = ()  # optional metrics to compute besides the defaults (core/metrics)
    unilateral: bool = False  # tyres push and never pull: one leaves the road at zero force
    # and lands again (docs/theory.md "One-way contact"); False: the linear (bilateral) model
    fatigue: tuple | None = None  # (core.fatigue.SNCurve, section modulus W [m^3]) of the
    # case's [fatigue] section: the fatigue metric's Miner damage (None: not computed)

    def __post_init__(self):
        if not (self.speed > 0 and math.isfinite(self.speed)):
            raise ValueError(f"speed must be positive, got {self.speed}")
        if not (self.dt > 0):
            raise ValueError("dt must be positive")
        if self.approach_length < 0 or self.free_vibration < 0:
            raise ValueError("approach_length and free_vibration must be >= 0")
        if self.decimate < 1:
            raise ValueError("decimate must be >= 1")
        if not math.isfinite(self.acceleration):
            raise ValueError(f"acceleration must be finite, got {self.acceleration}")

    @property
    def x0(self) -> float:
        a0 = self.vehicle.contacts[0].length
        return -self.approach_length - 0.5 * a0

    # the kinematics are asked for many times per scenario (packing, windows, metrics):
    # computed once (the dataclass is frozen; replace() makes a new instance)
    @functools.cached_property
    def x0s(self) -> np.ndarray:
        """(nc,) patch centres at t = 0 [m]."""
        if self.contact_x0 is not None:
            return np.asarray(self.contact_x0, dtype=float)
        return np.array([self.x0 - c.offset for c in self.vehicle.contacts])

    @functools.cached_property
    def speeds(self) -> np.ndarray:
        """(nc,) signed contact speeds [m/s] (+ along +x)."""
        if self.contact_speed is not None:
            return np.asarray(self.contact_speed, dtype=float)
        return np.full(self.vehicle.n_contacts, float(self.speed))

    @functools.cached_property
    def accels(self) -> np.ndarray:
        """(nc,) signed accelerations [m/s²] (+ along +x) once they have started."""
        if self.contact_accel is not None:
            return np.asarray(self.contact_accel, dtype=float)
        return np.full(self.vehicle.n_contacts, float(self.acceleration))

    @functools.cached_property
    def accel_times(self) -> np.ndarray:
        """(nc,) when each contact's acceleration starts [s]: for one vehicle, when the
        front of its leading patch reaches brake_at (it starts at x0s[0] + a0/2)."""
        if self.contact_accel_time is not None:
            return np.asarray(self.contact_accel_time, dtype=float)
        front = float(self.x0s[0]) + 0.5 * self.vehicle.contacts[0].length
        t_a = max((self.brake_at - front) / float(self.speed), 0.0)
        return np.full(self.vehicle.n_contacts, t_a)

    @functools.cached_property
    def stop_times(self) -> np.ndarray:
        """(nc,) when each contact stops [s] (inf: it never does)."""
        return kinematics.stop_time(self.speeds, self.accels, self.accel_times)

    @functools.cached_property
    def accelerating(self) -> bool:
        """True where some contact changes speed (the kernels' variable-speed path). Asked
        of every scenario a batch packs: from the fields, without making arrays."""
        if self.contact_accel is not None:
            return any(a != 0.0 for a in self.contact_accel)
        return self.acceleration != 0.0

    def time_at(self, i: int, x: float) -> float:
        """When contact i's centre reaches x [m] along its travel (inf: never; its start
        if it is past already)."""
        v, a = float(self.speeds[i]), float(self.accels[i])
        d = (x - float(self.x0s[i])) * (1.0 if v > 0 else -1.0)
        if d <= 0.0:
            return 0.0
        return kinematics.time_to_travel(v, a * (1.0 if v > 0 else -1.0),
                                         float(self.accel_times[i]), d)

    @functools.cached_property
    def exit_time(self) -> float:
        """Time at which the last patch has wholly left the deck [s], or where a vehicle
        stops before, its stop plus kinematics.STOPPED_RECORD."""
        L = self.bridge.length
        if not self.accelerating:
            t = 0.0
            for c, x0, v in zip(self.vehicle.contacts, self.x0s, self.speeds):
                t = max(t, (L + 0.5 * c.length - x0) / v if v > 0
                        else (x0 + 0.5 * c.length) / -v)
            return t
        t = 0.0
        for i, c in enumerate(self.vehicle.contacts):
            out = L + 0.5 * c.length if self.speeds[i] > 0 else -0.5 * c.length
            t_out = self.time_at(i, out)
            if math.isinf(t_out):
                t_out = float(self.stop_times[i]) + kinematics.STOPPED_RECORD
            t = max(t, t_out)
        return t

    @functools.cached_property
    def n_steps(self) -> int:
        return int(math.ceil(self.exit_time / self.dt - 1e-9)) + int(
            math.ceil(self.free_vibration / self.dt - 1e-9))

    def contact_positions(self, t) -> np.ndarray:
        """(T, nc) centre of each contact patch at times t [m]."""
        if self.accelerating:
            return kinematics.positions(self.x0s, self.speeds, self.accels,
                                        self.accel_times, self.stop_times, t)
        return self.x0s[None, :] + np.asarray(t, dtype=float)[:, None] * self.speeds[None, :]

    def contact_velocities(self, t) -> np.ndarray:
        """(T, nc) signed speed of each contact at times t [m/s]."""
        return kinematics.velocities(self.speeds, self.accels, self.accel_times,
                                     self.stop_times, t)

    def contact_accelerations(self, t) -> np.ndarray:
        """(T, nc) signed acceleration of each contact at times t [m/s²]."""
        return kinematics.accelerations(self.accels, self.accel_times, self.stop_times, t)

    @functools.cached_property
    def top_speeds(self) -> np.ndarray:
        """(nc,) the highest |speed| [m/s] of each contact over the run."""
        if not self.accelerating:
            return np.abs(self.speeds)
        v_end = self.contact_velocities(np.array([self.n_steps * self.dt]))[0]
        return np.maximum(np.abs(self.speeds), np.abs(v_end))

    def x_range(self) -> tuple[float, float]:
        """Span of x that any patch touches during the run (for generating profiles)."""
        return self._x_range

    @functools.cached_property
    def _x_range(self) -> tuple[float, float]:
        t_end = self.n_steps * self.dt
        lo, hi = math.inf, -math.inf
        x_end = self.contact_positions(np.array([t_end]))[0].tolist()
        for c, x0, x1 in zip(self.vehicle.contacts, self.x0s.tolist(), x_end):
            for x in (x0, x1):
                lo, hi = min(lo, x - 0.5 * c.length), max(hi, x + 0.5 * c.length)
        return lo, hi

    def on_road(self, profile) -> Scenario:
        """This scenario on another road: a copy whose kinematics, computed once, carry
        over (they do not depend on the road)."""
        return self._copy_with("profile", profile)

    def with_vehicle(self, vehicle) -> Scenario:
        """This scenario with an equal vehicle (vehicles.vehicle_key: the same matrices,
        contacts and outputs) as another object: a copy whose kinematics, computed once,
        carry over as in on_road (dataclasses.replace would work them out again)."""
        return self._copy_with("vehicle", vehicle)

    def _copy_with(self, name: str, value) -> Scenario:
        """A copy with one field changed and the cached properties kept (copy.copy,
        without its protocol's cost); only for fields they do not depend on."""
        out = object.__new__(type(self))
        out.__dict__.update(self.__dict__)
        object.__setattr__(out, name, value)
        return out

    def points(self):
        """(x [m] (n,), labels): the output points and their column labels."""
        return self._points

    @functools.cached_property
    def _points(self):
        pts = self.output_points
        if pts is None:
            pts = tuple(float(p) for p in self.bridge.default_output_points())
        labels = self.output_labels
        if labels is None and self.output_points is None:
            labels = tuple(self.bridge.output_labels())
        if labels is None:
            L = self.bridge.length
            labels = tuple("midspan" if abs(p - 0.5 * L) < 1e-9 * L else f"x{p:g}" for p in pts)
        return np.asarray(pts, dtype=float), labels


# A lane group (core/lanes.py) computes all its lanes, filled or not: a group of fewer
# scenarios than this runs them in the general kernel instead (core/solver.py; the same
# bits: the two kernels do the same arithmetic). One five-axle truck alone took 0.35 s in a
# group against 0.04 s in the general kernel, one scenario of five trucks 24.6 against
# 1.7 s; 8 quarter cars 14 against 11 ms, 256 of them (full groups) 43 against 101 ms
# (2026-12-25). Here, not in the kernels' modules: validate's estimate reads it.
LANE_MIN_FILL = 8


def acceleration_cutoff(omega: np.ndarray) -> float:
    """Highest frequency [Hz] in the deck accelerations: max(30 Hz, 1.5 f₁, f₃) (EN 1990
    A2.4.4.2.1, the frequency range for deck accelerations of railway bridges; under moving
    loads the unfiltered modal acceleration does not converge as modes are added). With
    fewer than three modes, the highest one stands in for f₃."""
    f = np.sort(np.asarray(omega, dtype=float)) / (2 * np.pi)
    return float(max(30.0, 1.5 * f[0], f[min(2, f.size - 1)]))


def layout_key(veh) -> tuple:
    """What a vehicle's channels and their names depend on: its model, pavement, output
    rows, contacts (how many, of which kind) and vehicle groups."""
    return (veh.model, veh.pavement, tuple(veh.outputs), tuple(c.kind for c in veh.contacts),
            veh.groups)


def channel_layout(sc: Scenario, NO: int, NL: int, NC: int):
    """(names, idx): the kernel's channels of this scenario and their index in the batch's
    channel axis. Blocks: deflection, acceleration, moment, velocity at each output point
    ('<label>_<quantity>'), the vehicle's output rows, then per contact its force on the
    deck ('contact_force_<i>') and deflection ('contact_deflection_<i>')."""
    _, labels = sc.points()
    names, idx = [], []
    for blk, q in enumerate(("displacement", "acceleration", "moment", "velocity")):
        for p, lab in enumerate(labels):
            names.append(f"{lab}_{q}")
            idx.append(blk * NO + p)
    for r, name in enumerate(sc.vehicle.outputs):
        names.append(name)
        idx.append(4 * NO + r)
    for i in range(sc.vehicle.n_contacts):
        names += [f"contact_force_{i}", f"contact_deflection_{i}"]
        idx += [4 * NO + NL + i, 4 * NO + NL + NC + i]
    return names, idx


def generalized_alpha(rho_inf: float) -> tuple[float, float, float, float]:
    """(α_m, α_f, γ, β) of the generalized-α method (Chung & Hulbert 1993) with spectral
    radius ρ∞ at infinite frequency: α_m = (2ρ∞ − 1)/(ρ∞ + 1), α_f = ρ∞/(ρ∞ + 1),
    γ = 1/2 − α_m + α_f, β = (1 − α_m + α_f)²/4 (second order, unconditionally stable)."""
    if not 0.0 <= rho_inf <= 1.0:
        raise ValueError(f"rho_inf must lie in [0, 1], got {rho_inf}")
    if rho_inf == 1.0:
        # α_m = α_f = 1/2 by the formulas: the same method on a linear system that starts in
        # balance, but an unbalanced start then alternates for ever; α_m = α_f = 0 (average
        # acceleration, also ρ∞ = 1) balances it at the first step
        return 0.0, 0.0, 0.5, 0.25
    am = (2.0 * rho_inf - 1.0) / (rho_inf + 1.0)
    af = rho_inf / (rho_inf + 1.0)
    g = 0.5 - am + af
    return am, af, g, 0.25 * (1.0 - am + af) ** 2


def road_table_bytes(n_steps: int, n_contacts: int) -> int:
    """Bytes a scenario's road tables (core/lane_roads.py) may take in its batch (none
    shared), for a scenario of a group whose longest lane runs n_steps: two numbers a step
    and contact in the batch's tables, and twice as many steps in a table made for it
    (before it is copied)."""
    return 16 * (3 * n_steps + 2) * n_contacts
