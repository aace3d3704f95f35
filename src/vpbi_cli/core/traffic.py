"""Several vehicles in one scenario (traffic).

Each vehicle keeps its own DOFs (the combined matrices are block-diagonal) and contacts; the
contacts carry their own start positions and signed speeds, which the kernel uses directly.
Vehicle 1 keeps the output names of a single vehicle (body_displacement, body_acceleration,
tire_force_i ...); vehicle k >= 2 gets the suffix ``_v{k}`` on its body outputs, and tyre /
pavement / axle outputs use the global contact index.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .scenario import Scenario
from .vehicles import Vehicle


@dataclass(frozen=True)
class TrafficVehicle:
    """vehicle, speed [m/s] > 0, direction +1 (enters at x = 0) or -1 (enters at x = L),
    entry_time [s]: when the front of its leading patch reaches its entry support (after the
    common approach run-up of the scenario); entry_offset [m]: how much further back than
    the common run-up it starts (the two add: offset + speed * entry_time);
    acceleration [m/s²] along its travel (negative: braking), constant from when the front
    of its leading patch is brake_at [m] past its entry support (core/kinematics.py)."""

    vehicle: Vehicle
    speed: float
    direction: int = 1
    entry_time: float = 0.0
    entry_offset: float = 0.0
    acceleration: float = 0.0
    brake_at: float = 0.0

    def __post_init__(self):
        if self.direction not in (1, -1):
            raise ValueError("direction must be +1 or -1")
        if not self.speed > 0:
            raise ValueError("speed must be positive")
        if self.entry_time < 0 or self.entry_offset < 0:
            raise ValueError("entry_time and entry_offset must be >= 0")


def combine(items, bridge_length: float, approach_length: float = 0.0):
    """(Vehicle, contact_x0, contact_speed, contact_accel, contact_accel_time) tuples for a
    list of TrafficVehicle."""
    if not items:
        raise ValueError("traffic needs at least one vehicle")
    veh = _combined(tuple(it.vehicle for it in items))
    x0s, vs, accs, t_as = [], [], [], []
    for it in items:
        a0 = it.vehicle.contacts[0].length
        run_up = approach_length + it.entry_offset + it.speed * it.entry_time
        lead = (-run_up - 0.5 * a0 if it.direction > 0
                else bridge_length + run_up + 0.5 * a0)
        t_a = max(run_up + it.brake_at, 0.0) / it.speed
        for c in it.vehicle.contacts:
            x0s.append(lead - it.direction * c.offset)
            vs.append(it.direction * it.speed)
            accs.append(it.direction * it.acceleration)
            t_as.append(t_a)
    return veh, tuple(x0s), tuple(vs), tuple(accs), tuple(t_as)


# the last few combined vehicles, by the identity of their parts: a sweep builds one
# traffic scenario per speed from the same vehicles; combining them anew for every
# scenario costs more than solving a short crossing, and would give solve() a new vehicle
# each time to compare (solver._sharing_vehicles). Vehicles are immutable: the same parts
# give the same combined vehicle.
_RECENT: list = []
_RECENT_SIZE = 8


def _combined(vehicles: tuple) -> Vehicle:
    """The vehicles as one (block-diagonal matrices, contacts and outputs renumbered)."""
    for parts, veh in _RECENT:
        if len(parts) == len(vehicles) and all(a is b for a, b in zip(parts, vehicles)):
            return veh
    veh = _combine_vehicles(vehicles)
    _RECENT.insert(0, (vehicles, veh))
    del _RECENT[_RECENT_SIZE:]
    return veh


def _combine_vehicles(vehicles: tuple) -> Vehicle:
    Ms, Cs, Ks, fs, contacts, outputs, groups = [], [], [], [], [], {}, []
    nv_tot = sum(veh.n_dof for veh in vehicles)
    nc_tot = sum(veh.n_contacts for veh in vehicles)
    dof0 = c0 = 0
    for k, veh in enumerate(vehicles):
        nv, nc = veh.n_dof, veh.n_contacts
        Ms.append(veh.mass)
        Cs.append(veh.damping)
        Ks.append(veh.stiffness)
        fs.append(veh.gravity_load)
        for c in veh.contacts:
            contacts.append(replace(c, dof=c.dof + dof0 if c.dof >= 0 else -1))
        for name, row in veh.outputs.items():
            new = np.zeros(3 * nv_tot + 3 * nc_tot)
            for blk in range(3):  # u, u̇, ü blocks
                new[blk * nv_tot + dof0: blk * nv_tot + dof0 + nv] = row[blk * nv:(blk + 1) * nv]
            for blk in range(3):  # F, d, d̈ blocks
                src = row[3 * nv + blk * nc: 3 * nv + (blk + 1) * nc]
                new[3 * nv_tot + blk * nc_tot + c0: 3 * nv_tot + blk * nc_tot + c0 + nc] = src
            outputs[_rename(name, k, c0)] = new
        groups.append((k + 1, tuple(range(c0, c0 + nc))))
        dof0 += nv
        c0 += nc
    mats = [_block_diag(m, nv_tot) for m in (Ms, Cs, Ks)]
    return Vehicle("traffic", mats[0], mats[1], mats[2], np.concatenate(fs), tuple(contacts),
                   outputs, vehicles[0].pavement, tuple(groups))


def _block_diag(blocks, n: int) -> np.ndarray:
    """(n, n) matrix with the square blocks on its diagonal (scipy.linalg.block_diag cost
    a quarter of a traffic scenario's set-up)."""
    out = np.zeros((n, n))
    i = 0
    for b in blocks:
        m = b.shape[0]
        out[i:i + m, i:i + m] = b
        i += m
    return out


def _rename(name: str, k: int, c0: int) -> str:
    for base in ("tire_force_", "pavement_deformation_", "axle_acceleration_"):
        if name.startswith(base):
            return f"{base}{int(name[len(base):]) + c0}"
    return name if k == 0 else f"{name}_v{k + 1}"


def traffic_scenario(bridge, items, **kw) -> Scenario:
    """A Scenario with several vehicles; kw as Scenario (dt, profile, approach_length ...)."""
    veh, x0s, vs, accs, t_as = combine(items, bridge.length, kw.get("approach_length", 0.0))
    varying = {} if not any(accs) else {"contact_accel": accs, "contact_accel_time": t_as}
    return Scenario(bridge, veh, items[0].speed, contact_x0=x0s, contact_speed=vs,
                    **varying, **kw)
