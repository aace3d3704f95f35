"""model = "planar" (the default with a planar preset): rigid bodies in bounce and pitch,
joined by hinges, on axles (core/planar.py). A preset (hs20, three_axle, five_axle) gives
every part; bodies / axles / hinges entries override part by part, the axle keys below
every axle."""

from __future__ import annotations

from typing import Literal, Optional

from pydantic import Field, model_validator

from .. import register_vehicle
from ..settings import (Acceleration, BrakeAt, Key, MAX_DAMPING, MAX_MASS, MAX_PARTS,
                        MAX_STIFFNESS, Settings, Speed, SpeedKmh, VehicleSettings)

PLANAR_PRESETS = ("hs20", "three_axle", "five_axle")
AXLE_SCALARS = ("axle_mass", "suspension_stiffness", "suspension_damping", "tire_stiffness",
                "tire_damping")


class BodyCfg(Settings):
    """A rigid body of a planar vehicle (bounce and pitch). With a preset, keys left out keep
    the preset's value."""

    mass: Optional[float] = Key(default=None, gt=0, le=MAX_MASS, description="kg", unit="kg")
    pitch_inertia: Optional[float] = Key(default=None, gt=0, le=MAX_MASS * 1e4,
                                         description="kg m^2 about the centre of mass",
                                         unit="kg m^2")


class AxleCfg(Settings):
    """An axle (unsprung mass on suspension and tyre) of a planar vehicle."""

    body: Optional[int] = Key(default=None, ge=0, description="index of its body (0-based)",
                              unit="-")
    x: Optional[float] = Key(default=None,
                             description="m, forward of the body's centre of mass", unit="m")
    mass: Optional[float] = Key(default=None, gt=0, le=MAX_MASS, description="kg, unsprung",
                                unit="kg")
    suspension_stiffness: Optional[float] = Key(default=None, gt=0, le=MAX_STIFFNESS,
                                                description="N/m", unit="N/m")
    suspension_damping: Optional[float] = Key(default=None, ge=0, le=MAX_DAMPING,
                                              description="N s/m", unit="N s/m")
    tire_stiffness: Optional[float] = Key(default=None, gt=0, le=MAX_STIFFNESS,
                                          description="N/m", unit="N/m")
    tire_damping: Optional[float] = Key(default=None, ge=0, le=MAX_DAMPING,
                                        description="N s/m", unit="N s/m")


class HingeCfg(Settings):
    """A hinge (fifth wheel) joining two bodies of a planar vehicle."""

    body_front: Optional[int] = Key(default=None, ge=0, unit="-")
    x_front: Optional[float] = Key(default=None,
                                   description="m, forward of the front body's centre "
                                                 "of mass (negative: behind it)", unit="m")
    body_rear: Optional[int] = Key(default=None, ge=0, unit="-")
    x_rear: Optional[float] = Key(default=None,
                                  description="m, forward of the rear body's centre of mass",
                                  unit="m")


class PlanarSettings(VehicleSettings):
    key_hints = {"body_mass": "each body has its own mass: override one with bodies = "
                              "[{mass = ...}, ...]"}

    model: Literal["planar"] = "planar"
    preset: Optional[Literal["hs20", "three_axle", "five_axle"]] = Field(
        default=None,
        description="hs20 (VBI model comparison n.d. Table 2), three_axle (Steel-concrete "
                    "pavement study n.d. Table 2) or five_axle (Xu et al. 2025 Table 2), "
                    "whose values bodies / axles / hinges entries and the axle keys below "
                    "override")
    speed: Speed = None
    speed_kmh: SpeedKmh = None
    acceleration: Acceleration = 0.0
    brake_at: BrakeAt = 0.0
    axle_mass: Optional[float] = Key(default=None, gt=0, le=MAX_MASS,
                                     description="kg, unsprung mass of every axle", unit="kg")
    suspension_stiffness: Optional[float] = Key(default=None, gt=0, le=MAX_STIFFNESS,
                                                description="N/m, every axle", unit="N/m")
    suspension_damping: Optional[float] = Key(default=None, ge=0, le=MAX_DAMPING,
                                              description="N s/m, every axle", unit="N s/m")
    tire_stiffness: Optional[float] = Key(default=None, gt=0, le=MAX_STIFFNESS,
                                          description="N/m, every axle", unit="N/m")
    tire_damping: Optional[float] = Key(default=None, ge=0, le=MAX_DAMPING,
                                        description="N s/m, every axle", unit="N s/m")
    bodies: Optional[list[BodyCfg]] = Field(
        default=None, max_length=MAX_PARTS,
        description="planar vehicle bodies; with a preset, entry i overrides "
                    "body i (missing keys keep the preset's)")
    axles: Optional[list[AxleCfg]] = Field(
        default=None, max_length=MAX_PARTS,
        description="planar vehicle axles, front to back; with a preset, entry "
                    "i overrides axle i")
    hinges: Optional[list[HingeCfg]] = Field(default=None, max_length=MAX_PARTS,
                                             description="planar vehicle hinges")

    @model_validator(mode="after")
    def _complete(self):
        if self.preset is None:
            _check_complete(self)
        return self

    def axle_overrides(self) -> dict:
        """The axle keys given (they apply to every axle)."""
        return {k: getattr(self, k) for k in AXLE_SCALARS if getattr(self, k) is not None}


def _check_complete(v: PlanarSettings) -> None:
    """A planar vehicle without a preset must give every value of every part."""
    if not v.bodies or not v.axles:
        raise ValueError("model = \"planar\" without a preset needs bodies and axles "
                         "([[vehicle.bodies]] and [[vehicle.axles]] tables)")
    scal = v.axle_overrides()
    for name, items in (("bodies", v.bodies), ("axles", v.axles), ("hinges", v.hinges or [])):
        for i, item in enumerate(items):
            for key in type(item).model_fields:
                if getattr(item, key) is None and not (
                        name == "axles" and (key in scal or f"axle_{key}" in scal
                                             or key == "tire_damping")):
                    raise ValueError(f"{name}[{i}].{key} is required for a planar vehicle "
                                     f"without a preset")


@register_vehicle("planar", PlanarSettings, implied_by={"preset": PLANAR_PRESETS})
def build(s: PlanarSettings, pavement: dict):
    from ....core.planar import PRESETS, custom_parts, planar_vehicle

    base = PRESETS[s.preset]() if s.preset is not None else None

    def dump(items):
        return None if items is None else [it.model_dump() for it in items]

    try:
        parts = custom_parts(base, dump(s.bodies), dump(s.axles), dump(s.hinges),
                             s.axle_overrides())
        return planar_vehicle(*parts, name=s.preset or "planar", **pavement)
    except (KeyError, IndexError) as exc:
        raise ValueError(f"a part refers to a body that does not exist (index {exc}); "
                         f"bodies are numbered from 0 in [[vehicle.bodies]] order") from None
