"""Case files: the pydantic models of a study, loading, overrides and error messages.

The only TOML-aware module. Every model forbids unknown keys. Errors are raised as
``CaseError`` whose message names the file, the key path, what was wrong and what is allowed;
the CLI prints it and exits with code 2.

The [bridge], [vehicle], [[traffic]] and [pavement] sections are each validated by the
settings class of the model they name (or imply, or default to): the registries of
study/models, which hold each model's keys with its builder. A key of another model is
refused with the models that take it.

Defaults (documented in the README with sources): the quarter truck of Long-span arch bridge study n.d. (Table 3),
the 25 m bridge of the VPBI study (EI = 4.87e10 N m², m̄ = 18358 kg/m), the asphalt layer of
Steel-concrete pavement study n.d. (density 2400 kg/m³, 0.10 m) and the pavement coefficients K_p = 1.27e10 N/m³,
C_p = 5.0e7 N s/m³.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import math
import os
import re
import stat
import sys
import typing
from pathlib import Path
from typing import Annotated, Literal, Optional, Union

from pydantic import (
    BaseModel,
    Field,
    SerializeAsAny,
    ValidationError,
    WrapValidator,
    create_model,
    field_validator,
    model_serializer,
    model_validator,
)

from ..errors import CaseError  # noqa: F401  (its home; imported from here by most modules)
from ..core.roughness import SAMPLES_PER_WAVELENGTH, road_period, road_samples
from ..fmt import count as fmt_count
from .models import (BRIDGE_MODELS, PAVEMENT_MODELS, VEHICLE_MODELS, UnknownModel, discover,
                     on_change)
from .models.pavements.layer import LayerPavement, MaterialCfg  # noqa: F401
# (MAX_MODULUS, MAX_PARTS and is_finite_number are imported from here by other modules)
from .models.settings import (MAX_MODULUS, MAX_PARTS, Key, ModelSettings,  # noqa: F401
                              Settings, is_finite_number, number_or_auto)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


_Model = Settings
_number_or_auto = number_or_auto
PavementCfg = LayerPavement  # the keys of the built-in pavements (study/material.py)

NAME_PATTERN = r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,99}$"
MAX_ROAD_SAMPLES = 2**24  # one generated road period (128 MiB of float64)
MAX_CASE_BYTES = 10 * 2**20


def check_study_name(name: str) -> str:
    """A results folder name: one path component of letters, digits, '_', '.', '-', not
    starting with '.' (so never '.', '..' or a hidden folder), at most 100 characters."""
    if not re.fullmatch(NAME_PATTERN, name):
        raise ValueError(f"{name!r} is not a usable folder name; allowed: 1-100 letters, "
                         f"digits, '_', '.' or '-', not starting with '.' or '-'")
    return name


class StudyCfg(_Model):
    name: str = Field(default="study", description="study name; results go to "
                      "results/<name>/ (letters, digits, _ . -; not starting with . or -)")
    description: str = Field(default="", max_length=10000)

    @field_validator("name")
    @classmethod
    def _name(cls, v):
        return check_study_name(v)


# ------------------------------------------------------------ the model sections

class TrafficKeys(_Model):
    """What a [[traffic]] entry adds to the keys of its vehicle model: its direction and
    where or when it enters (a row of identical vehicles: count, gap)."""

    direction: Literal["+x", "-x"] = Field(
        default="+x", description="+x enters at x = 0, -x enters at the far end")
    entry_time: float = Key(default=0.0, ge=0,
                            description="s after the common run-up at which its front "
                                          "patch reaches its entry support", unit="s")
    entry_offset: float = Key(default=0.0, ge=0,
                              description="m further back than the common run-up at the "
                                            "start (an alternative to entry_time)", unit="m")
    count: int = Key(default=1, ge=1, le=100, description="a row of this many vehicles", unit="-")
    gap: float = Key(default=15.0, ge=0,
                     description="m from one vehicle's last axle to the next one's first "
                                   "(rows, count > 1)", unit="m")

    @model_validator(mode="after")
    def _one_entry(self):
        if "entry_time" in self.model_fields_set and "entry_offset" in self.model_fields_set \
                and self.entry_time > 0 and self.entry_offset > 0:
            raise ValueError("give entry_time or entry_offset, not both")
        return self


@functools.lru_cache(maxsize=None)
def traffic_class(vehicle_settings: type) -> type:
    """The settings of a [[traffic]] entry of a vehicle model: its keys, then TrafficKeys'.
    Kept under its name in this module, so that a case pickles (a worker process)."""
    name = f"{vehicle_settings.__name__}InTraffic"
    while name in globals():
        name += "_"
    cls = type(name, (TrafficKeys, vehicle_settings),
               {"__module__": __name__, "__qualname__": name,
                "__doc__": vehicle_settings.__doc__})
    globals()[name] = cls
    return cls


# Look-up tables of every registered model's keys, one per section, for the code that
# finds a key by its dotted path whatever the model (sweep axes and their units:
# study/grid.py). They validate nothing: each section is validated by its model's own
# class (_section below); their fields follow the registries (_refresh_key_tables).
class BridgeKeys(_Model):
    """[bridge]: the keys of the registered bridge models (study/models/bridges)."""


class VehicleKeys(_Model):
    """[vehicle]: the keys of the registered vehicle models (study/models/vehicles)."""


class TrafficEntryKeys(_Model):
    """[[traffic]] entries: the vehicle models' keys and TrafficKeys'."""


class PavementKeys(_Model):
    """[pavement]: the keys of the registered pavement models (study/models/pavements)."""


KEY_TABLES = {BridgeKeys: BRIDGE_MODELS, VehicleKeys: VEHICLE_MODELS,
              TrafficEntryKeys: VEHICLE_MODELS, PavementKeys: PAVEMENT_MODELS}


def _refresh_key_tables() -> None:
    for table, registry in KEY_TABLES.items():
        merged = {}
        classes = [m.settings for m in registry.values()]
        if table is TrafficEntryKeys:
            classes = [traffic_class(c) for c in classes]
        for cls in classes:
            for name, f in cls.model_fields.items():
                merged.setdefault(name, f)
        table.__pydantic_fields__ = merged


def section_class(registry, raw, traffic: bool = False) -> type | None:
    """The settings class that validates a section's raw keys (None: no model chosen)."""
    if not isinstance(raw, dict):
        return None
    try:
        cls = registry.choose(raw).settings
    except ValueError:
        return None
    return traffic_class(cls) if traffic else cls


def validate_section(registry, raw, traffic: bool = False):
    """A section's settings, validated by the class of the model it names or implies
    (study/models.Registry.choose); pydantic's ValidationError otherwise (its locations
    relative to the section)."""
    try:
        m = registry.choose(raw)
    except UnknownModel as exc:
        key = getattr(exc, "key", "model")
        raise ValidationError.from_exception_data(
            "section", [{"type": "value_error", "loc": (key,), "input": raw.get(key),
                         "ctx": {"error": exc}}]) from None
    cls = traffic_class(m.settings) if traffic else m.settings
    return cls.__pydantic_validator__.validate_python(raw)  # (model_validate, one call less)


def _section(registry):
    """The validator of a model section: a dict is validated by its model's class, a
    section already validated is kept (model_copy), anything else is refused as not a
    table."""
    def validate(value, handler):
        if isinstance(value, ModelSettings):
            return value
        if not isinstance(value, dict):
            return handler(value)
        return validate_section(registry, value)
    return validate


def _traffic_entries(value, handler):
    """[[traffic]]: each entry validated by its vehicle model's class (TrafficKeys added),
    every entry's errors reported with its index."""
    if value is None or not isinstance(value, list):
        return handler(value)  # (None, or not a list: pydantic's own message)
    if len(value) > MAX_PARTS:
        raise ValidationError.from_exception_data("traffic", [{
            "type": "too_long", "loc": (), "input": value,
            "ctx": {"field_type": "List", "max_length": MAX_PARTS,
                    "actual_length": len(value)}}])
    out, errors = [], []
    for i, item in enumerate(value):
        if isinstance(item, ModelSettings):
            out.append(item)
            continue
        if not isinstance(item, dict):
            errors.append({"type": "dict_type", "loc": (i,), "input": item})
            continue
        try:
            out.append(validate_section(VEHICLE_MODELS, item, traffic=True))
        except ValidationError as err:
            errors += [_init_error(e, (i,)) for e in err.errors()]
    if errors:
        raise ValidationError.from_exception_data("traffic", errors)
    return out


def _init_error(e: dict, prefix: tuple) -> dict:
    """An error of ValidationError.errors() as one to raise again, its location prefixed."""
    out = {"type": e["type"], "loc": prefix + tuple(e["loc"]), "input": e.get("input")}
    if "ctx" in e:
        out["ctx"] = e["ctx"]
    return out


def _default(registry):
    return lambda: registry.default.settings()


# the registered models' keys: every model file registers itself on import
discover()
_refresh_key_tables()
on_change(_refresh_key_tables)


RoughnessClass = Literal["smooth", "A", "B", "C", "D", "E", "F", "G", "H"]


class RoughnessCfg(_Model):
    class_: RoughnessClass = Field(default="smooth", alias="class",
                                   description="smooth, or ISO 8608 class A..H")
    profile_file: Optional[str] = Field(
        default=None, description="CSV of x [m], elevation [m, up +]; relative to the case. "
                                  "The road is the polyline through the points, followed "
                                  "as given (however densely it is written)")
    seed: int = Key(default=1, ge=0, le=2**63 - 1, unit="-")
    realizations: int = Key(default=1, ge=1, le=100000, unit="-")
    n_min: float = Key(default=0.01, gt=0, le=100.0, description="cycle/m", unit="cycle/m")
    n_max: float = Key(default=10.0, gt=0, le=1000.0, description="cycle/m", unit="cycle/m")

    @model_validator(mode="after")
    def _band(self):
        if self.n_min >= self.n_max:
            raise ValueError(f"n_min ({self.n_min}) must be below n_max ({self.n_max})")
        n = road_samples(self.n_min, self.n_max)
        if n > MAX_ROAD_SAMPLES:
            raise ValueError(f"n_min = {self.n_min:g}, n_max = {self.n_max:g} cycle/m need "
                             f"{fmt_count(n)} samples per road period "
                             f"({road_period(self.n_min):g} m "
                             f"at {1 / (SAMPLES_PER_WAVELENGTH * self.n_max):.3g} m); "
                             f"allowed: at most {MAX_ROAD_SAMPLES:,} (raise n_min or lower "
                             f"n_max)")
        if self.profile_file is not None and self.class_ != "smooth":
            raise ValueError("give either class or profile_file, not both")
        return self


class SolverCfg(_Model):
    dt: Union[Annotated[float, Field(gt=0)], Literal["auto"]] = Key(
        default="auto",
        description="s, or \"auto\": per scenario, the step that follows the fastest "
                    "motion that matters (deck modes to the acceleration cut-off, the "
                    "vehicle and pavement, the road at this speed) within solver.tolerance",
                    unit="s")
    contact: Literal["unilateral", "bilateral"] = Field(
        default="unilateral",
        description="unilateral: tyres push and never pull (a tyre leaves the road at zero "
                    "force and lands again); bilateral: the linear model of the papers, "
                    "whose tyre forces may go tensile")
    tolerance: float = Key(default=0.005, ge=1e-4, le=0.1,
                           description="relative accuracy the \"auto\" dt aims at "
                                         "(0.005 = 0.5 %: 26 steps per period of the "
                                         "fastest forcing); checked by vpbi validate "
                                         "--convergence", unit="-")
    scheme: Literal["generalized_alpha", "newmark"] = Field(
        default="generalized_alpha",
        description="time integrator: generalized_alpha (Chung & Hulbert 1993, second order, "
                    "damps unresolved high frequencies to rho_inf per step) or newmark "
                    "(newmark_gamma, newmark_beta)")
    rho_inf: float = Key(default=0.8, ge=0.0, le=1.0,
                         description="generalized_alpha: spectral radius at infinite "
                                       "frequency (1 = average acceleration, no damping)", unit="-")
    newmark_gamma: float = Key(default=0.5, ge=0.5, le=1.0,
                               description="scheme = newmark only", unit="-")
    newmark_beta: float = Key(default=0.25, ge=0.0, le=0.5,
                              description="scheme = newmark only", unit="-")
    approach_length: Union[Annotated[float, Field(ge=0, le=1e5)], Literal["auto"]] = Key(
        default="auto",
        description="m of road before the deck, or \"auto\": long enough for the vehicle's "
                    "slowest decaying motion to fall to 1 % before the deck (the response "
                    "is developed; at most 300 m)", unit="m")
    free_vibration: float = Key(default=0.0, ge=0, le=1e5,
                                description="s after the vehicle leaves", unit="s")

    @field_validator("approach_length", mode="before")
    @classmethod
    def _approach_or_auto(cls, v):
        return _number_or_auto(v, "a length in metres", False, 0.0, 1e5)

    @field_validator("dt", mode="before")
    @classmethod
    def _dt_or_auto(cls, v):
        if isinstance(v, (int, float)) and not isinstance(v, bool) and v <= 0:
            raise ValueError("must be \"auto\" or a time step in seconds (> 0)")
        return _number_or_auto(v, "a time step in seconds", False, 0.0, None)

    @model_validator(mode="after")
    def _scheme_keys(self):
        given = [k for k in ("newmark_gamma", "newmark_beta") if k in self.model_fields_set]
        if self.scheme == "generalized_alpha" and given:
            raise ValueError(f"{', '.join(given)} apply to scheme = \"newmark\"; "
                             f"generalized_alpha takes rho_inf")
        if self.scheme == "newmark" and "rho_inf" in self.model_fields_set:
            raise ValueError("rho_inf applies to scheme = \"generalized_alpha\"")
        return self

    def integrator(self) -> dict:
        """Scenario keywords gamma, beta, alpha_m, alpha_f of the chosen scheme."""
        if self.scheme == "newmark":
            return dict(gamma=self.newmark_gamma, beta=self.newmark_beta, alpha_m=0.0,
                        alpha_f=0.0)
        from ..core.scenario import generalized_alpha

        am, af, g, b = generalized_alpha(self.rho_inf)
        return dict(gamma=g, beta=b, alpha_m=am, alpha_f=af)


class OutputCfg(_Model):
    histories: bool = True
    decimate: int = Key(default=1, ge=1, le=10**9, unit="-")
    points: Optional[list[float]] = Key(
        default=None, max_length=100,
        description="m from the x = 0 support: extra output points, reported "
                    "as max_x<pos>_displacement / _acceleration (e.g. x12p5)", unit="m")
    metrics: list[str] = Field(
        default_factory=list, max_length=100,
        description="optional metrics to compute besides the peaks and indices: "
                    "\"dieckmann\" (pedestrian comfort of the deck), \"ride_comfort\" "
                    "(body r.m.s. and ISO 2631-1 a_wz), \"fatigue\" (rainflow of the "
                    "moments, [fatigue] for the damage), or \"all\"")

    @field_validator("metrics")
    @classmethod
    def _known_metrics(cls, v):
        from ..core.metrics import METRICS

        optional = [m for m, obj in METRICS.items() if not getattr(obj, "default", True)]
        bad = [m for m in v if m != "all" and m not in optional]
        if bad:
            raise ValueError(f"unknown metric {bad[0]!r}; allowed: "
                             f"{', '.join(optional + ['all'])}")
        if {"fatigue", "all"} & set(v):
            import importlib.util

            if importlib.util.find_spec("rainflow") is None:
                raise ValueError("the fatigue metric counts cycles with the rainflow "
                                 "package, which is not installed (a dependency of vpbi): "
                                 "pip install 'rainflow>=3.2,<4'")
        return v


SAMPLE_METHODS = ("random", "lhs", "sobol", "halton", "sobol-sa")
MAX_SAMPLE = 1_000_000


class SampleCfg(_Model):
    """[sample]: n points drawn over the keys of [sample.vars] (study/sample.py)."""

    n: int = Key(ge=1, le=MAX_SAMPLE, unit="-",
                 description="points of the design (sobol, sobol-sa: a power of two, "
                             "rounded up; sobol-sa: the base sample, n (k + 2) scenarios)")
    method: Literal["random", "lhs", "sobol", "halton", "sobol-sa"] = Field(
        default="lhs", description="random, lhs, sobol, halton (scipy.stats.qmc) or "
                                   "sobol-sa (Saltelli's design for Sobol indices, SALib)")
    seed: int = Key(default=0, ge=0, le=2**32 - 1, unit="-")
    vars: dict[str, dict] = Field(
        min_length=1, description="case key (as a [sweep] axis names it) = {dist = "
                                  "\"<scipy.stats name>\", <its parameters>}")


class ExtremesCfg(_Model):
    """[extremes]: `vpbi report` fits the maxima of blocks of consecutive scenarios
    (report/extremes.py)."""

    block: int = Key(default=10, ge=1, le=10**6, unit="-",
                     description="scenarios per block (consecutive case_ids of one grid "
                                 "point, or of the sample): a block's maximum is one draw")
    distribution: Literal["gumbel_r", "genextreme"] = Field(
        default="gumbel_r", description="scipy.stats name of the law fitted to the block "
                                        "maxima: gumbel_r, or genextreme (GEV)")
    return_period: float = Key(default=100.0, gt=1.0, le=1e9, unit="-",
                               description="in blocks: the characteristic value is the "
                                           "law's 1 - 1/return_period fractile")
    metrics: Optional[list[str]] = Field(
        default=None, description="summary columns to fit (default: the report's metrics)")


class FatigueCfg(_Model):
    """[fatigue]: the section and detail whose Miner damage the fatigue metric gives per
    crossing (EN 1993-1-9 Fig. 7.1: slope m1 from the detail category at N_C down to the
    constant amplitude fatigue limit at N_D, slope m2 down to the cut-off at N_L). One
    section for every output point. Needs output.metrics to name "fatigue"."""

    section_modulus: float = Key(
        gt=0, le=1e3, unit="m^3",
        description="elastic section modulus W of the fatigue detail: stress = moment / W")
    detail_category: float = Key(
        gt=0, le=1e4, unit="MPa",
        description="detail category: the stress range Δσ_C in MPa at N_C cycles (e.g. 71, "
                    "EN 1993-1-9 Tables 8.1-8.10)")
    m1: float = Key(default=3.0, gt=0, le=100, unit="-", description="S-N slope down to N_D")
    m2: float = Key(default=5.0, gt=0, le=100, unit="-",
                    description="S-N slope from N_D to the cut-off N_L")
    N_C: float = Key(default=2e6, gt=0, le=1e15, unit="-",
                     description="cycles at which the detail category is defined")
    N_D: float = Key(default=5e6, gt=0, le=1e15, unit="-",
                     description="cycles at the constant amplitude fatigue limit")
    N_L: float = Key(default=1e8, gt=0, le=1e15, unit="-",
                     description="cycles at the cut-off limit (no damage below its range)")
    gamma_Ff: float = Key(default=1.0, gt=0, le=10, unit="-",
                          description="partial factor on the stress ranges")
    gamma_Mf: float = Key(default=1.0, gt=0, le=10, unit="-",
                          description="partial factor on the fatigue strength")

    @model_validator(mode="after")
    def _ordered(self):
        if not self.N_C <= self.N_D < self.N_L:
            raise ValueError(f"N_C = {self.N_C:g}, N_D = {self.N_D:g}, N_L = {self.N_L:g}: "
                             f"allowed: N_C <= N_D < N_L (EN 1993-1-9: 2e6, 5e6, 1e8)")
        return self

    def curve(self):
        """(core.fatigue.SNCurve in Pa, W [m^3]) as Scenario.fatigue holds it."""
        from ..core.fatigue import SNCurve

        return (SNCurve(self.detail_category * 1e6, self.m1, self.m2, self.N_C, self.N_D,
                        self.N_L, self.gamma_Ff, self.gamma_Mf), self.section_modulus)



# ----------------------------------------------------------------- random traffic streams

MIX_KEYS = ("share", "gross_weight", "speed_kmh")
STREAM_VEHICLES_LIMIT = 20  # vehicles of one scenario (study/stream.py: why this many)


def stream_limit_text(what: str) -> str:
    """Why a stream of more than STREAM_VEHICLES_LIMIT vehicles per scenario is refused."""
    return (f"{what}: at most {STREAM_VEHICLES_LIMIT} vehicles in one scenario for now: "
            f"every vehicle of a scenario is solved at every step of the whole stream, and "
            f"the step's cost grows with the square of the vehicles' unknowns "
            f"(benchmarks/README.md, \"Streams\"); allowed: a stream of at most "
            f"{STREAM_VEHICLES_LIMIT} vehicles (fewer vehicles, a shorter duration or a "
            f"lower flow_per_hour)")


class MixEntry(_Model):
    """A [[stream.mix]] entry: a vehicle ([vehicle]'s keys, a preset or an inline model;
    no speed of its own) with its share of the stream, its gross weight as a factor on the
    vehicle's own masses and its speed [km/h], each a number or a distribution table
    (study/distributions.py)."""

    vehicle: Annotated[VehicleKeys, WrapValidator(_section(VEHICLE_MODELS)),
                       SerializeAsAny()]
    share: float = Key(gt=0, le=1e6, unit="-",
                       description="share of the stream's vehicles (the shares are "
                                   "normalised to sum to 1)")
    gross_weight: Union[Annotated[float, Field(gt=0, le=100)], dict] = Key(
        default=1.0, unit="-", description="factor on the vehicle's own masses (not the "
                                          "pavement's contact plates): a number or "
                                          "{dist = \"<scipy.stats name>\", ...}")
    speed_kmh: Union[Annotated[float, Field(gt=0, le=3600)], dict] = Key(
        unit="km/h", description="speed: a number or {dist = \"<scipy.stats name>\", ...} "
                                 "(truncated at 0 where it could go below)")

    @model_serializer(mode="wrap")
    def _flat(self, handler):
        """Written back as the file has it: the vehicle's keys beside the mix keys."""
        out = handler(self)
        vehicle = out.pop("vehicle", {}) or {}
        return {**vehicle, **out}


def _mix_entries(value, handler):
    """[[stream.mix]]: each entry's mix keys, and its vehicle validated by its model's
    class, errors reported with the entry's index and the key as the file has it."""
    if value is None or not isinstance(value, list):
        return handler(value)
    out, errors = [], []
    for i, item in enumerate(value):
        if isinstance(item, MixEntry):
            out.append(item)
            continue
        if not isinstance(item, dict):
            errors.append({"type": "dict_type", "loc": (i,), "input": item})
            continue
        own = {k: item[k] for k in MIX_KEYS if k in item}
        rest = {k: v for k, v in item.items() if k not in MIX_KEYS}
        if "speed" in rest:
            errors.append({"type": "value_error", "loc": (i, "speed"), "input": rest["speed"],
                           "ctx": {"error": ValueError(
                               "a mix entry's speed is speed_kmh (a number or a "
                               "distribution)")}})
            continue
        try:
            own["vehicle"] = validate_section(VEHICLE_MODELS, rest)
        except ValidationError as err:
            errors += [_init_error(e, (i,)) for e in err.errors()]
            own["vehicle"] = None
        try:
            if own["vehicle"] is not None:
                out.append(MixEntry.model_validate(own))
        except ValidationError as err:
            errors += [_init_error(e, (i,)) for e in err.errors()]
    if errors:
        raise ValidationError.from_exception_data("mix", errors)
    return handler(out)


class StreamCfg(_Model):
    """[stream]: a random stream of vehicles in place of [vehicle] / [[traffic]]
    (study/stream.py draws it, one draw per road realisation)."""

    vehicles: Optional[int] = Key(
        default=None, ge=1, unit="-",
        description=f"vehicles of the stream (all directions together); or duration. At "
                    f"most {STREAM_VEHICLES_LIMIT} per scenario for now")
    duration: Optional[float] = Key(
        default=None, gt=0, le=1e6, unit="s",
        description="s from the first vehicle's entry within which vehicles enter; or "
                    "vehicles")
    flow_per_hour: float = Key(gt=0, le=36000, unit="1/h",
                               description="vehicles per hour in each direction")
    direction: Literal["+x", "-x", "both"] = Field(
        default="+x", description="+x enters at x = 0, -x at the far end, both: a stream "
                                  "each way at flow_per_hour")
    headway: Literal["exponential", "constant"] = Field(
        default="exponential",
        description="exponential: free flow, min_gap plus an exponential time between "
                    "entries; constant: 3600 / flow_per_hour s between entries")
    min_gap: Optional[float] = Key(
        default=None, ge=0, le=3600, unit="s",
        description="exponential headway: the least time between two entries in one "
                    "direction (default 1 s)")
    seed: int = Key(default=1, ge=0, le=2**63 - 1, unit="-",
                    description="realisation r draws its stream from child r of this seed "
                                "(not the road's: the two are independent)")
    mix: Annotated[list[MixEntry], WrapValidator(_mix_entries)] = Field(
        min_length=1, max_length=MAX_PARTS,
        description="[[stream.mix]]: vehicles with their share, gross_weight and speed_kmh")

    @field_validator("vehicles")
    @classmethod
    def _few_enough(cls, v):
        if v is not None and v > STREAM_VEHICLES_LIMIT:
            raise ValueError(stream_limit_text(f"vehicles = {v}"))
        return v

    @model_validator(mode="after")
    def _consistent(self):
        if (self.vehicles is None) == (self.duration is None):
            raise ValueError("give vehicles (a count) or duration [s], one of the two")
        if self.headway == "constant" and self.min_gap is not None:
            raise ValueError("min_gap applies to headway = \"exponential\"; a constant "
                             "headway is 3600 / flow_per_hour s: remove min_gap")
        gap = self.gap()
        mean = 3600.0 / self.flow_per_hour
        if self.headway == "exponential" and not mean > gap:
            raise ValueError(f"flow_per_hour = {self.flow_per_hour:g} is a mean headway of "
                             f"{mean:.4g} s, which min_gap = {gap:g} s does not allow; "
                             f"allowed: flow_per_hour below 3600 / min_gap = "
                             f"{3600.0 / gap if gap > 0 else math.inf:.6g} per hour")
        return self

    def gap(self) -> float:
        """The least headway [s] of an exponential stream (min_gap, default 1 s)."""
        return 1.0 if self.min_gap is None else self.min_gap


class Case(_Model):
    study: StudyCfg = StudyCfg()
    vehicle: Annotated[VehicleKeys, WrapValidator(_section(VEHICLE_MODELS)),
                       SerializeAsAny()] = Field(default_factory=_default(VEHICLE_MODELS))
    pavement: Annotated[PavementKeys, WrapValidator(_section(PAVEMENT_MODELS)),
                        SerializeAsAny()] = Field(default_factory=_default(PAVEMENT_MODELS))
    bridge: Annotated[BridgeKeys, WrapValidator(_section(BRIDGE_MODELS)),
                      SerializeAsAny()] = Field(default_factory=_default(BRIDGE_MODELS))
    roughness: RoughnessCfg = RoughnessCfg()
    solver: SolverCfg = SolverCfg()
    output: OutputCfg = OutputCfg()
    fatigue: Optional[FatigueCfg] = Field(
        default=None, description="section modulus and detail category for the fatigue "
                                  "metric's Miner damage (output.metrics = [\"fatigue\"])")
    traffic: Annotated[Optional[list[TrafficEntryKeys]], WrapValidator(_traffic_entries),
                       SerializeAsAny()] = Field(
        default=None, max_length=MAX_PARTS,
        description="several vehicles in one scenario (replaces [vehicle]); sweep their keys "
                    "as \"traffic[0].speed_kmh\" (0-based)")
    stream: Optional[StreamCfg] = Field(
        default=None, description="a random stream of vehicles (replaces [vehicle] and "
                                  "[[traffic]]): one draw per road realisation")
    sweep: dict[str, Union[list, dict, str]] = Field(
        default_factory=dict,
        description="axes: span, speed, speed_kmh, contact_patch, Kp, Cp or any numeric "
                    "dotted key path; values as a list or {start, stop, step|num}; "
                    "combine = 'product' | 'zip'")
    sample: Optional[SampleCfg] = Field(
        default=None, description="a sampling design over case keys, beside or instead "
                                  "of [sweep] (every grid point sampled)")
    extremes: Optional[ExtremesCfg] = Field(
        default=None, description="block maxima fitted by vpbi report: a Gumbel or GEV law "
                                  "and the characteristic value at a return period")

    @model_validator(mode="after")
    def _vehicle_or_traffic(self):
        if self.traffic is not None and "vehicle" in self.model_fields_set:
            raise ValueError("[vehicle] and [[traffic]] exclude each other: with [[traffic]] "
                             "each entry is a vehicle (move the [vehicle] keys into them)")
        if self.stream is not None:
            given = [f"[{s}]" if s == "vehicle" else "[[traffic]]"
                     for s in ("vehicle", "traffic") if s in self.model_fields_set]
            if given:
                raise ValueError(f"[stream] and {' and '.join(given)} exclude each other: "
                                 f"a stream's vehicles are its [[stream.mix]] entries")
        return self

    @model_validator(mode="after")
    def _fatigue_asked(self):
        if self.fatigue is not None and not {"fatigue", "all"} & set(self.output.metrics):
            raise ValueError("[fatigue] is read by the fatigue metric, which the case does "
                             "not ask for; allowed: add \"fatigue\" to output.metrics, or "
                             "remove [fatigue]")
        return self


def case_json_schema() -> dict:
    """The JSON Schema of case files (`vpbi schema`, for editors): each model section as
    one of its registered models' tables."""
    def union(classes):
        return Union[tuple(classes)] if len(classes) > 1 else classes[0]

    def models(registry):
        return [m.settings for m in registry.values()]

    doc = create_model(
        "Case", __base__=Case, __module__=__name__,
        **{name: (union(models(registry)), Field(default_factory=_default(registry)))
           for name, registry in (("vehicle", VEHICLE_MODELS), ("pavement", PAVEMENT_MODELS),
                                  ("bridge", BRIDGE_MODELS))},
        traffic=(Optional[list[union([traffic_class(c) for c in models(VEHICLE_MODELS)])]],
                 Case.model_fields["traffic"]))
    return _flat_mix(doc.model_json_schema(by_alias=True))


def _flat_mix(schema: dict) -> dict:
    """A [[stream.mix]] entry as the file writes it: its vehicle's keys (of any vehicle
    model, a speed of their own aside) beside the mix keys, not under "vehicle"."""
    defs = schema.get("$defs", {})
    mix = defs.get("MixEntry")
    if mix is None:
        return schema
    variants: dict = {}  # key -> its schema in each model that has it (model, preset...)
    for m in VEHICLE_MODELS.values():  # (each model's table is in the schema: [vehicle])
        for k, v in defs.get(m.settings.__name__, {}).get("properties", {}).items():
            if k not in ("speed", "speed_kmh") and v not in variants.setdefault(k, []):
                variants[k].append(v)
    own = {k: v[0] if len(v) == 1 else {"anyOf": v} for k, v in variants.items()}
    props = mix["properties"]
    props.pop("vehicle", None)
    mix["properties"] = {**own, **props}
    mix["required"] = [k for k in mix.get("required", []) if k != "vehicle"]
    return schema


# ---------------------------------------------------------------------------- loading

def _fmt_loc(loc) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _where_key(model_cls, loc, raw):
    """(the class that validated the table holding the key at ``loc``, its registry or
    None): a model section's own class, chosen from its raw keys."""
    cls, node, registry = model_cls, raw, None
    for part in loc[:-1]:
        if isinstance(node, (dict, list)):
            try:
                node = node[part]
            except (KeyError, IndexError, TypeError):
                node = None
        else:
            node = None
        if isinstance(part, int):  # an entry of a list of tables: its table's keys
            if cls is TrafficEntryKeys:
                cls, registry = section_class(VEHICLE_MODELS, node, traffic=True), \
                    VEHICLE_MODELS
            elif cls is MixEntry:  # a mix entry's keys are its vehicle's (and MIX_KEYS)
                cls, registry = section_class(VEHICLE_MODELS, node), VEHICLE_MODELS
            continue
        field = _field_named(cls, part)
        table = _table_type(field.annotation) if field is not None else None
        if table is None:
            return None, None
        cls, registry = table, None
        if table in KEY_TABLES and table is not TrafficEntryKeys:
            registry = KEY_TABLES[table]
            cls = section_class(registry, node)
    return cls, registry


def _field_named(cls, name):
    if cls is None:
        return None
    field = cls.model_fields.get(name)
    if field is None:
        for f in cls.model_fields.values():
            if f.alias == name:
                return f
    return field


def _allowed_keys(model_cls, loc, raw=None) -> list[str]:
    """Keys allowed at the parent of ``loc`` (for unknown-key messages)."""
    cls, _ = _where_key(model_cls, loc, raw)
    return [] if cls is None else [f.alias or n for n, f in cls.model_fields.items()]


def _unknown_key(model_cls, loc, raw) -> str:
    """The message for a key its table does not take: which models take it where it is
    another model's key, else the keys allowed there."""
    cls, registry = _where_key(model_cls, loc, raw)
    key = loc[-1]
    if registry is not None and cls is not None:
        name = cls.model_fields["model"].default
        hint = cls.key_hints.get(key)
        owners = [m for m in registry.owners(key) if m != name]
        if hint or owners:
            takes = hint or "only for model = " + " or ".join(f"\"{m}\"" for m in owners)
            return f"not for model = \"{name}\" ({takes}); remove it"
    allowed = [] if cls is None else [f.alias or n for n, f in cls.model_fields.items()]
    return f"unknown key; allowed here: {', '.join(allowed)}"


def _table_type(ann):
    """The model class of a table key (T, Optional[T], list[T] or Optional[list[T]]), else
    None."""
    while typing.get_origin(ann) in (Union, list):
        args = [a for a in typing.get_args(ann) if a is not type(None)]
        if len(args) != 1:
            return None
        ann = args[0]
    return ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None


def _blamed(path: str, loc: str, overrides: dict | None) -> str:
    """'FILE: key.path', or '--set KEY=VALUE: key.path' where --set gave that key."""
    for key, item in (overrides or {}).items():
        if loc == key or loc.startswith(key + ".") or loc.startswith(key + "["):
            return f"--set {_short_repr(item)[1:-1]}: {loc}"
    return f"{path}: {loc}"


def format_validation_error(path: str, err: ValidationError, model_cls=None,
                            overrides: dict | None = None, raw: dict | None = None) -> str:
    """One line per error: 'FILE: key.path: what is wrong (got ...)'. An error at a key given
    by --set is blamed on the option ('--set bridge.spam=1: ...'), not on the file. ``raw``:
    the tables validated (which model's keys a section holds)."""
    model_cls = model_cls or Case
    lines = []
    for e in err.errors()[:MAX_ERROR_LINES]:
        loc = _fmt_loc(e["loc"])
        where = _blamed(path, loc, overrides) if loc else f"{path}: (top level)"
        if e["type"] == "extra_forbidden":
            lines.append(f"{where}: {_unknown_key(model_cls, e['loc'], raw)}")
        elif e["type"] == "missing":
            lines.append(f"{where}: required key is missing")
        elif e["type"] in ("model_type", "dict_type", "model_attributes_type"):
            lines.append(f"{where}: must be a table (a [section] or {{ key = value, ... }}) "
                         f"(got {_short_repr(e.get('input'))})")
        else:
            msg = e["msg"].removeprefix("Value error, ")
            got = e.get("input")
            got_s = ""
            if got is not None and not isinstance(got, dict):
                got_s = f" (got {_short_repr(got)})"
            lines.append(f"{where}: {msg}{got_s}")
    more = err.error_count() - len(lines)
    if more > 0:
        lines.append(f"{path}: ... and {more:,} more error(s)")
    return "\n".join(lines)


# errors listed of one case file: a generated file with 200 000 unknown tables printed
# 200 000 lines, and the first ones say what is wrong with the rest
MAX_ERROR_LINES = 20


def _short_repr(x, limit: int = 80) -> str:
    try:
        text = repr(x)
    except ValueError:  # an int too long to print
        return f"<{type(x).__name__}>"
    return text if len(text) <= limit else text[:limit - 3] + "..."


def parse_value(text: str):
    """A --set value: a TOML value if it parses as one, else a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except (tomllib.TOMLDecodeError, ValueError, RecursionError):
        # ValueError: an integer beyond Python's digit limit; nothing meant as a number
        return text


def apply_overrides(raw: dict, overrides: list[str], path: str) -> tuple[dict, dict]:
    """(raw with the --set values, {dotted key: 'KEY=VALUE' as given})."""
    raw = copy.deepcopy(raw)
    given = {}
    for item in overrides or []:
        if "=" not in item:
            raise CaseError(f"--set {item!r}: expected KEY=VALUE, e.g. --set bridge.span=30")
        if "\n" in item or "\r" in item:
            # a TOML value ends at the line's end: what followed was read as keys of its own
            # and silently dropped
            raise CaseError(f"--set {_short_repr(item)}: holds a line break; allowed: one "
                            f"KEY=VALUE on one line per --set (give --set again for another "
                            f"key; a string with a line break is written \"...\\n...\")")
        key, val = item.split("=", 1)
        parts = [p.strip() for p in key.strip().split(".")]
        if parts[0] == "sweep" and len(parts) > 1:
            parts = ["sweep", ".".join(parts[1:])]
        if not all(parts):
            raise CaseError(f"--set {_short_repr(item)}: expected KEY=VALUE with a dotted "
                            f"key such as bridge.span")
        if parts[0] != "sweep" and any("[" in p for p in parts):
            raise CaseError(f"--set {_short_repr(item)[1:-1]}: --set does not index lists; "
                            f"edit the entry in the case file, or sweep it: [sweep] "
                            f"\"{key.strip()}\" = [...]")
        if len(item) > MAX_CASE_BYTES:
            raise CaseError(f"--set {_short_repr(item)}: value longer than "
                            f"{MAX_CASE_BYTES // 2**20} MiB")
        node = raw
        for i, p in enumerate(parts[:-1]):
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise CaseError(f"--set {item}: {'.'.join(parts[:i + 1])} is not a section "
                                f"(a table) in {path}")
        node[parts[-1]] = parse_value(val.strip())
        given[".".join(parts)] = item
    return raw, given


def read_user_file(path: Path, what: str, max_bytes: int, where: str = "") -> bytes:
    """The bytes of a user's input file. Refuses what is not a regular file (a folder,
    /dev/zero, a FIFO that would block) and files over ``max_bytes``, with CaseError."""
    path = Path(path)
    lead = f"{where}: " if where else ""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise CaseError(f"{lead}{path}: {what} not found") from None
    except (OSError, ValueError) as exc:
        raise CaseError(f"{lead}{path}: cannot read {what}: {exc}") from None
    if not stat.S_ISREG(st.st_mode):
        kind = "a folder" if stat.S_ISDIR(st.st_mode) else "not a regular file"
        raise CaseError(f"{lead}{path}: {what} is {kind}; expected a regular file")
    if st.st_size > max_bytes:
        raise CaseError(f"{lead}{path}: {what} is {st.st_size / 2**20:.1f} MiB; allowed: at "
                        f"most {max_bytes / 2**20:.0f} MiB")
    try:
        with open(path, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise CaseError(f"{lead}{path}: cannot read {what}: {exc.strerror or exc}") from None
    if len(data) > max_bytes:
        raise CaseError(f"{lead}{path}: {what} is larger than {max_bytes / 2**20:.0f} MiB")
    return data


def read_toml(path: Path) -> tuple[dict, bytes]:
    data = read_user_file(path, "case file", MAX_CASE_BYTES)
    try:
        # utf-8-sig: a byte-order mark, which some Windows editors put first, is dropped
        return tomllib.loads(data.decode("utf-8-sig")), data
    except UnicodeDecodeError:
        raise CaseError(f"{path}: not a UTF-8 text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{path}: malformed TOML: {exc}") from None
    except RecursionError:
        raise CaseError(f"{path}: malformed TOML: arrays or tables nested too deeply") from None
    except ValueError as exc:  # e.g. an integer beyond Python's digit limit
        raise CaseError(f"{path}: cannot read a value: {exc}") from None


class LoadedCase:
    """A validated case with where it came from (path, SHA-256 of the file bytes) and notes
    for the user (warnings) made while loading it."""

    def __init__(self, case: Case, path: Path, sha256: str, raw: dict,
                 notes: list | None = None):
        self.case = case
        self.path = path
        self.sha256 = sha256
        self.raw = raw
        self.notes = list(notes or [])

    @property
    def base_dir(self) -> Path:
        return self.path.parent


INT64 = (-2**63, 2**63 - 1)


def _integer_out_of_range(value, loc: str = ""):
    """(key path, value) of the first integer outside TOML's 64-bit range, else None.
    tomllib reads any integer, but TOML allows 64-bit ones, and every numeric key of a case
    is a float or a small int: a larger one can only overflow a conversion later."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return None if INT64[0] <= value <= INT64[1] else (loc, value)
    items = value.items() if isinstance(value, dict) else \
        enumerate(value) if isinstance(value, list) else ()
    for k, v in items:
        sub = f"{loc}[{k}]" if isinstance(k, int) else (f"{loc}.{k}" if loc else str(k))
        found = _integer_out_of_range(v, sub)
        if found:
            return found
    return None


def _refuse_huge_integers(raw: dict, path: str, overrides: dict | None) -> None:
    found = _integer_out_of_range(raw)
    if found is None:
        return
    loc, value = found
    where = _blamed(path, loc, overrides)
    digits = len(str(abs(value))) if abs(value) < 10**4000 else "over 4000"
    raise CaseError(f"{where}: an integer of {digits} digits is outside TOML's 64-bit "
                    f"range; allowed: integers from -2^63 to 2^63-1, or a float (written "
                    f"with a point or an exponent: 1.0e12)")


def validate_dict(raw: dict, path: str, overrides: dict | None = None) -> Case:
    _refuse_huge_integers(raw, path, overrides)
    try:
        return Case.model_validate(raw)
    except ValidationError as err:
        raise CaseError(format_validation_error(path, err, overrides=overrides,
                                                raw=raw)) from None
    except RecursionError:
        raise CaseError(f"{path}: values nested too deeply") from None


def load_case(path, overrides: list[str] | None = None) -> LoadedCase:
    path = Path(path)
    raw, data = read_toml(path)
    raw, given = apply_overrides(raw, overrides or [], str(path))
    notes = _overrides_replace_axes(raw, given)
    study = raw.setdefault("study", {})
    if isinstance(study, dict) and "name" not in study:
        study["name"] = _safe_name(path.stem)
    case = validate_dict(raw, str(path), given)
    return LoadedCase(case, path, hashlib.sha256(data).hexdigest(), raw, notes)


def _overrides_replace_axes(raw: dict, given: dict) -> list[str]:
    """--set KEY=V on a key that [sweep] also sets: the override wins and the axis is
    dropped (a note says so); an axis that sets several keys (contact_patch) is exit 2."""
    from .grid import SHORTHANDS

    sweep = raw.get("sweep")
    if not isinstance(sweep, dict):
        return []
    notes = []
    for key, item in given.items():
        if key.startswith("sweep."):
            continue
        for axis in list(sweep):
            paths = SHORTHANDS.get(axis, (axis,))
            if key not in paths:
                continue
            if len(paths) > 1:
                raise CaseError(f"--set {item}: {key} is swept together with "
                                f"{', '.join(p for p in paths if p != key)} by sweep.{axis}; "
                                f"change the axis instead: --set 'sweep.{axis}=[[...]]'")
            del sweep[axis]
            notes.append(f"--set {item} replaces the axis sweep.{axis} (runs {key} at the "
                         f"given value only)")
    return notes


def _safe_name(stem: str) -> str:
    out = "".join(c if (c.isalnum() or c in "_.-") else "_" for c in stem)[:100]
    out = out.lstrip(".-")
    return out or "study"
