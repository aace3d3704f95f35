"""model = "quarter_car" (the default): body, axle and tyre (and the pavement's contact
plate), core/vehicles.py; preset = "quarter_truck" is its defaults, the quarter truck of
Long-span arch bridge study n.d. (Table 3)."""

from __future__ import annotations

from typing import Literal, Optional

from pydantic import Field

from .. import register_vehicle
from ..settings import (Acceleration, BrakeAt, Key, MAX_DAMPING, MAX_MASS, MAX_STIFFNESS, Speed,
                        SpeedKmh, VehicleSettings)


class QuarterCarSettings(VehicleSettings):
    model: Literal["quarter_car"] = Field(
        default="quarter_car",
        description="a registered vehicle model: moving_force, moving_mass, sprung_mass, "
                    "quarter_car (default), planar (or a planar preset), ...")
    preset: Optional[Literal["quarter_truck"]] = Field(
        default=None, description="quarter_truck (Long-span arch bridge study n.d. Table 3: "
                                  "the quarter_car defaults)")
    speed: Speed = None
    speed_kmh: SpeedKmh = None
    acceleration: Acceleration = 0.0
    brake_at: BrakeAt = 0.0
    body_mass: Optional[float] = Key(
        default=None, gt=0, le=MAX_MASS,
        description="kg; sprung mass; default 4500 (Long-span arch bridge study n.d.)", unit="kg")
    axle_mass: float = Key(default=650.0, gt=0, le=MAX_MASS,
                           description="kg, unsprung mass", unit="kg")
    suspension_stiffness: float = Key(default=5.7e5, gt=0, le=MAX_STIFFNESS,
                                      description="N/m", unit="N/m")
    suspension_damping: float = Key(default=2.1e4, ge=0, le=MAX_DAMPING,
                                    description="N s/m", unit="N s/m")
    tire_stiffness: float = Key(default=3.0e6, gt=0, le=MAX_STIFFNESS,
                                description="N/m", unit="N/m")
    tire_damping: float = Key(default=0.0, ge=0, le=MAX_DAMPING, description="N s/m", unit="N s/m")


@register_vehicle("quarter_car", QuarterCarSettings,
                  implied_by={"preset": ("quarter_truck",)})
def build(s: QuarterCarSettings, pavement: dict):
    from ....core.vehicles import quarter_car

    return quarter_car(4500.0 if s.body_mass is None else s.body_mass, s.axle_mass,
                       s.suspension_stiffness, s.suspension_damping, s.tire_stiffness,
                       s.tire_damping, **pavement)
