"""What every model's settings share: the strict base class of a case-file table, the
base classes of a bridge's, vehicle's and pavement's settings, the key types several models
use (number of modes, damping ratio, speed, EI) and the bounds that keep one scenario's
set-up small.

A model's settings class lists its keys in the order the resolved case.toml writes them;
its ``model`` field comes first, ``Literal[name] = name``. A numeric key declares its unit
with ``Key(..., unit=...)``: the sweep axes' summary columns carry it (study/grid.key_unit).
"""

from __future__ import annotations

import math
from typing import Annotated, Any, ClassVar, Literal, Optional, Union

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field
from pydantic_core import PydanticUndefined

# bounds that keep one scenario's set-up small (no multi-GiB eigen-problem or road)
MAX_SPEED = 1000.0  # m/s; above 200 km/h is only a plausibility warning
MAX_ACCELERATION = 50.0  # m/s^2; beyond tyre grip (about 1 g) is a plausibility warning
MAX_PARTS = 50  # bodies, axles, hinges, layers, traffic entries
MAX_SPANS = 100
MAX_SPAN = 5000.0  # m: the longest bridge spans are about 2 km (suspension bridges)
MAX_FE_ELEMENTS = 2000
MAX_MODULUS = 1e12  # Pa (steel is 2.1e11)
MAX_MASS = 1e7  # kg of one vehicle part
MAX_STIFFNESS = 1e12  # N/m of a vehicle spring
MAX_DAMPING = 1e10  # N s/m of a vehicle damper
MAX_DENSITY = 25000.0  # kg/m^3 (the densest metals are about 22600)
MAX_FILE_MODES = 1000  # mode columns of a modes file
DEFAULT_EI = 4.87e10  # N m², the 25 m bridge of the VPBI study


def Key(default: Any = PydanticUndefined, *, unit: str, **rules) -> Any:  # noqa: N802
    """A pydantic Field whose unit is declared: "m", "N/m^3", "-" for a pure number. The
    unit is stored in the field's JSON-schema extras, where study/grid.key_unit finds it for
    an axis column's unit and `vpbi schema` shows it; ``rules`` are Field's (bounds,
    description)."""
    return Field(default, json_schema_extra={"unit": unit}, **rules)


def declared_unit(field) -> str | None:
    """The unit a field declares with Key, else None."""
    extra = field.json_schema_extra
    return extra.get("unit") if isinstance(extra, dict) else None


class Settings(BaseModel):
    """A table of the case file. strict: no bool read as a number (speed_kmh = true), no
    string read as a bool (histories = "off"); allow_inf_nan=False: inf and nan fail every
    numeric key; unknown keys are refused."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True, strict=True,
                              allow_inf_nan=False)


class ModelSettings(Settings):
    """The settings of a registered model (study/models): ``model`` is its first field.
    ``key_hints`` {key of another model: advice}: what the message for that key says
    instead of which models take it."""

    key_hints: ClassVar[dict] = {}


class BridgeSettings(ModelSettings):
    """A bridge model's settings. Besides ``model`` it has ``modes`` (a number or "auto",
    resolved from the probe bridge's frequencies: core/contracts.AutoModes)."""

    def model_name(self) -> str:
        return self.model

    def ei(self) -> float | None:
        """EI [N m²] where the bridge has one uniform value (`vpbi modes` writes it beside
        the modes it exports), else None."""
        return None

    def cheap_to_build(self) -> bool:
        """True where building the bridge costs less than keeping it for the grid points
        that share it (study/build.bridge_cached): a closed form."""
        return False


class VehicleSettings(ModelSettings):
    """A vehicle model's settings: ``speed`` [m/s] or ``speed_kmh`` (exactly one, or one
    swept: study/grid.py) besides its own keys."""

    def speed_ms(self) -> float:
        return self.speed if self.speed is not None else self.speed_kmh / 3.6


class PavementSettings(ModelSettings):
    """A pavement model's settings."""


def is_finite_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def number_or_auto(value, what: str, integer: bool, lo: float, hi: float | None):
    """One clear message for keys that take a number or "auto" (a Union would report one
    line per alternative)."""
    if value == "auto":
        return value
    ok_type = (isinstance(value, int) if integer else isinstance(value, (int, float))) \
        and not isinstance(value, bool)
    ok = ok_type and math.isfinite(value) and value >= lo and (hi is None or value <= hi)
    if not ok:
        rng = f"{lo:g} to {hi:g}" if hi is not None else f"> {lo:g}"
        raise ValueError(f"must be \"auto\" or {what} ({rng})")
    return float(value) if not integer else value


def _modes_or_auto(v):
    return number_or_auto(v, "a whole number of modes", True, 1, 200)


def _ratio_or_ratios(v):
    """One clear message for a number or a list of numbers in [0, 1)."""
    values = v if isinstance(v, list) else [v]
    ok = 0 < len(values) <= MAX_FILE_MODES and all(
        is_finite_number(r) and 0 <= r < 1 for r in values)
    if not ok:
        raise ValueError(f"must be a damping ratio in [0, 1) or a list of them (one per "
                         f"mode, at most {MAX_FILE_MODES})")
    return v


# bridge.modes: a count or "auto"
Modes = Annotated[Union[Annotated[int, Field(ge=1, le=200)], Literal["auto"]],
                  BeforeValidator(_modes_or_auto)]
MODES_HELP = ("number of modes, or \"auto\": every mode up to the fastest forcing (see "
              "solver.dt), at least twice the deck-acceleration cut-off max(30 Hz, 1.5 f1, "
              "f3) and 3 modes (the static correction adds the rest)")

# bridge.damping_ratio: one value, or one per mode where the model allows it
DampingRatio = Annotated[Union[float, list[float]], BeforeValidator(_ratio_or_ratios)]

# vehicle speed: one of the two
Speed = Annotated[Optional[float], Key(gt=0, le=MAX_SPEED, description="m/s", unit="m/s")]
SpeedKmh = Annotated[Optional[float], Key(gt=0, le=MAX_SPEED * 3.6, description="km/h",
                                          unit="km/h")]
# a changing speed (docs/theory.md "Variable speed"): the rate, and where it starts
Acceleration = Annotated[float, Key(
    ge=-MAX_ACCELERATION, le=MAX_ACCELERATION, unit="m/s^2",
    description="m/s^2 along the travel, negative to brake (default 0: constant speed); "
                "constant from brake_at until the vehicle stops, where it then stays")]
BrakeAt = Annotated[float, Key(
    ge=0, le=MAX_SPAN * MAX_SPANS, unit="m",
    description="m past the entry support: where the front of the leading patch is when "
                "the acceleration starts (default 0: as it enters the deck)")]
# the keys of [vehicle] that say how it moves, not what it is: a vehicle model is built
# from the others (study/build._vehicle_key)
MOTION_KEYS = frozenset({"speed", "speed_kmh", "acceleration", "brake_at"})


def one_damping_ratio(s, message: str) -> None:
    """A model that takes one damping ratio for every mode refuses a list (``message``)."""
    if isinstance(s.damping_ratio, list):
        raise ValueError(message)


def given_ei(s) -> float | None:
    """EI [N m²] where the settings give one (flexural_rigidity, or elastic_modulus x
    second_moment), else None."""
    if s.flexural_rigidity is not None:
        return s.flexural_rigidity
    if s.elastic_modulus is not None:
        return s.elastic_modulus * s.second_moment
    return None


def check_one_rigidity(s) -> None:
    """flexural_rigidity, or elastic_modulus with second_moment: one way, given whole."""
    has_ei = s.flexural_rigidity is not None
    has_e, has_i = s.elastic_modulus is not None, s.second_moment is not None
    if has_ei and (has_e or has_i):
        raise ValueError("give either flexural_rigidity or elastic_modulus + second_moment, "
                         "not both")
    if has_e != has_i:
        raise ValueError("elastic_modulus and second_moment must be given together")


def check_supports(supports, unit: str) -> None:
    """bridge.supports: None, or at least two positions [unit], strictly ascending."""
    if supports is not None and (len(supports) < 2 or any(
            b <= a for a, b in zip(supports, supports[1:]))):
        raise ValueError(f"supports needs at least two positions [{unit}], strictly "
                         f"ascending")
