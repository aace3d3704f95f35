"""model = "moving_force" and "moving_mass": the vehicle as one load (a constant force, or
a mass that follows the deck), core/vehicles.py."""

from __future__ import annotations

from typing import Literal, Optional

from pydantic import Field

from .. import register_vehicle
from ..settings import Acceleration, BrakeAt, Key, MAX_MASS, Speed, SpeedKmh, VehicleSettings

MOVING_MASS_DEFAULT = 5150.0  # kg, the quarter truck's sprung and unsprung masses


class MovingForceSettings(VehicleSettings):
    model: Literal["moving_force"] = "moving_force"
    speed: Speed = None
    speed_kmh: SpeedKmh = None
    acceleration: Acceleration = 0.0
    brake_at: BrakeAt = 0.0
    body_mass: Optional[float] = Key(default=None, gt=0, le=MAX_MASS,
                                     description="kg; the load is its weight; default 5150",
                                     unit="kg")


class MovingMassSettings(VehicleSettings):
    model: Literal["moving_mass"] = "moving_mass"
    speed: Speed = None
    speed_kmh: SpeedKmh = None
    acceleration: Acceleration = 0.0
    brake_at: BrakeAt = 0.0
    body_mass: Optional[float] = Key(default=None, gt=0, le=MAX_MASS,
                                     description="kg; total mass; default 5150", unit="kg")


def _mass(s) -> float:
    return MOVING_MASS_DEFAULT if s.body_mass is None else s.body_mass


@register_vehicle("moving_force", MovingForceSettings)
def build_force(s: MovingForceSettings, pavement: dict):
    from ....core.vehicles import moving_force

    # a constant force feels neither the pavement nor the road: only the patch size counts
    return moving_force(_mass(s), contact_length=pavement["contact_length"],
                        contact_width=pavement["contact_width"])


@register_vehicle("moving_mass", MovingMassSettings)
def build_mass(s: MovingMassSettings, pavement: dict):
    from ....core.vehicles import moving_mass

    return moving_mass(_mass(s), **pavement)
