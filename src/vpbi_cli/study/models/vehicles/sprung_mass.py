"""model = "sprung_mass": one mass on a spring-damper (the VBI model comparison's SDM),
core/vehicles.py."""

from __future__ import annotations

from typing import Literal, Optional

from pydantic import Field

from .. import register_vehicle
from ..settings import (Acceleration, BrakeAt, Key, MAX_DAMPING, MAX_MASS, MAX_STIFFNESS, Speed,
                        SpeedKmh, VehicleSettings)


class SprungMassSettings(VehicleSettings):
    model: Literal["sprung_mass"] = "sprung_mass"
    speed: Speed = None
    speed_kmh: SpeedKmh = None
    acceleration: Acceleration = 0.0
    brake_at: BrakeAt = 0.0
    body_mass: Optional[float] = Key(
        default=None, gt=0, le=MAX_MASS,
        description="kg; sprung mass; default 4500 (Long-span arch bridge study n.d.)", unit="kg")
    suspension_stiffness: float = Key(default=5.7e5, gt=0, le=MAX_STIFFNESS,
                                      description="N/m", unit="N/m")
    suspension_damping: float = Key(default=2.1e4, ge=0, le=MAX_DAMPING,
                                    description="N s/m", unit="N s/m")


@register_vehicle("sprung_mass", SprungMassSettings)
def build(s: SprungMassSettings, pavement: dict):
    from ....core.vehicles import sprung_mass

    return sprung_mass(4500.0 if s.body_mass is None else s.body_mass,
                       s.suspension_stiffness, s.suspension_damping, **pavement)
