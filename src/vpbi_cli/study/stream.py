"""[stream]: a random stream of vehicles, drawn once per road realisation.

    [stream]
    vehicles = 6                 # or duration = 60.0 [s]
    flow_per_hour = 900          # in each direction
    direction = "both"           # "+x", "-x" or "both"
    headway = "exponential"      # free flow: min_gap + an exponential time; or "constant"
    min_gap = 1.0                # s
    seed = 7
    [[stream.mix]]
    preset = "five_axle"
    share = 0.3
    gross_weight = {dist = "truncnorm", a = -2, b = 2, loc = 1.0, scale = 0.15}
    speed_kmh = {dist = "norm", loc = 80, scale = 8}

The draw (``draw``) is a pure function of the stream's settings (StreamSpec, parsed once
with its distributions: study/distributions.py, the one reader of that syntax) and a
numpy Generator. Realisation r of a grid point draws from child r of
SeedSequence([stream.seed, STREAM_DOMAIN]) (``stream_rng``): the same numbers at any batch
size, on any executor, and apart from the road's, which come from roughness.seed.

Times. In each direction the entries form a renewal process: headway h_1 after t = 0,
then h_2, ... (exponential: min_gap + Exp(3600 / flow - min_gap); constant: 3600 / flow).
The directions' entries are merged in time and shifted so that the first is at 0: an
entry_time [s] is when a vehicle's front patch reaches its entry support, after the
common run-up (core/traffic.TrafficVehicle). ``vehicles = n`` keeps the first n entries,
``duration = D`` those before D. Each vehicle then draws its mix entry (by the shares),
its weight scale and its speed from a generator of its own (child 2), so vehicle k's
attributes do not depend on the flow, the headways or how many vehicles follow.

A realisation is solved, for now, as one [[traffic]] scenario of its vehicles
(``stream_items``), every one of them simulated from t = 0; so the vehicles of one
scenario are bounded (schema.STREAM_VEHICLES_LIMIT, benchmarks/README.md "Streams").
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np

from ..core.traffic import TrafficVehicle
from ..core.vehicles import RIGID, SPRING, G
from .distributions import Bounds, Distribution, parse
from .schema import STREAM_VEHICLES_LIMIT, CaseError, StreamCfg, stream_limit_text

STREAM_DOMAIN = 0x5354524D  # "STRM": a stream's seeds never meet a road's (roughness.seed)
DIRECTIONS = {"+x": (1,), "-x": (-1,), "both": (1, -1)}
SPEED_BOUNDS = Bounds(lo=0.0, lo_open=True, hi=3600.0)  # km/h: speed > 0, <= 1000 m/s
WEIGHT_BOUNDS = Bounds(lo=0.0, lo_open=True, hi=100.0)  # a factor on the masses
CHUNK = 256  # headways drawn at a time in one direction (a duration stream)


@dataclass(frozen=True)
class MixItem:
    """One mix entry, parsed: its vehicle settings (no speed), its share (normalised), its
    weight scale and its speed [km/h], each a number or a Distribution."""

    vehicle: object
    share: float
    weight: float | Distribution
    speed_kmh: float | Distribution

    def weight_ends(self) -> tuple:
        """The lightest and the heaviest weight scale it can draw (one for a number)."""
        w = self.weight
        return (w,) if isinstance(w, float) else (float(w.a), float(w.b))

    def top_speed_kmh(self) -> float:
        """The highest speed [km/h] it can draw (the step and the run-up follow it)."""
        return self.speed_kmh if isinstance(self.speed_kmh, float) else float(self.speed_kmh.b)


@dataclass(frozen=True)
class StreamSpec:
    """[stream] parsed: entries kept (``count`` vehicles, or those within ``duration``
    [s]), mean headway [s] per direction, the directions (+1, -1), the headway law, the
    least exponential headway [s], the seed, the mix, and notes for the user (shares
    normalised, speeds truncated)."""

    count: int | None
    duration: float | None
    mean_headway: float
    directions: tuple
    headway: str
    min_gap: float
    seed: int
    mix: tuple
    notes: tuple = ()


@dataclass(frozen=True)
class Draw:
    """The vehicles of one realisation, in order of entry: entry_time [s] (the first 0),
    direction (+1 enters at x = 0, -1 at the far end), type (0-based index of its
    [[stream.mix]] entry), weight_scale [-] (factor on its own masses) and speed_kmh
    [km/h]."""

    entry_time: np.ndarray
    direction: np.ndarray
    type: np.ndarray
    weight_scale: np.ndarray
    speed_kmh: np.ndarray
    over: bool = False  # more than STREAM_VEHICLES_LIMIT vehicles (the rest not drawn)

    def __len__(self) -> int:
        return int(self.entry_time.size)

    @property
    def span(self) -> float:
        """Time from the first entry to the last [s]."""
        return float(self.entry_time.max(initial=0.0))


# ------------------------------------------------------------------------- the settings

def spec_of(cfg: StreamCfg, where: str) -> StreamSpec:
    """The stream's settings parsed: its distributions read (CaseError naming ``where``
    and the key for a name scipy does not have, a parameter it does not take, a weight
    that can reach 0), shares normalised and speeds that could reach 0 km/h truncated
    (each with a note)."""
    notes = []
    total = sum(m.share for m in cfg.mix)
    if abs(total - 1.0) > 1e-9:
        notes.append(f"{where}: stream.mix: the shares sum to {total:g}, not 1; each is "
                     f"divided by {total:g} (" + ", ".join(
                         f"mix[{j}] {m.share / total:.4g}" for j, m in enumerate(cfg.mix))
                     + ")")
    mix = []
    for j, m in enumerate(cfg.mix):
        at = f"{where}: stream.mix[{j}]"
        weight = (float(m.gross_weight) if not isinstance(m.gross_weight, dict) else
                  parse(m.gross_weight, f"{at}.gross_weight", WEIGHT_BOUNDS, "gross_weight"))
        speed = (float(m.speed_kmh) if not isinstance(m.speed_kmh, dict) else
                 _speed(m.speed_kmh, f"{at}.speed_kmh", notes))
        mix.append(MixItem(m.vehicle, m.share / total, weight, speed))
    mean = 3600.0 / cfg.flow_per_hour
    return StreamSpec(cfg.vehicles, cfg.duration, mean, DIRECTIONS[cfg.direction],
                      cfg.headway, cfg.gap(), cfg.seed, tuple(mix), tuple(notes))


def _speed(spec: dict, where: str, notes: list) -> Distribution:
    """A speed distribution [km/h]; one that can go to 0 or below is truncated to
    positive speeds (a note says what it keeps), unless the table truncates it itself."""
    free = parse(spec, where)
    if free.a <= 0.0 and not free.truncated:
        d = parse({**spec, "truncate": True}, where, SPEED_BOUNDS, "speed_kmh")
        notes.append(f"{where}: {free.text()} can go below 0 km/h; drawn truncated to "
                     f"speeds above 0 ({100 * d.mass:.4g} % of its mass)")
        return d
    return parse(spec, where, SPEED_BOUNDS, "speed_kmh")


@functools.lru_cache(maxsize=64)
def _spec_cached(text: str) -> StreamSpec:
    return spec_of(StreamCfg.model_validate_json(text), "[stream]")


def case_spec(cfg: StreamCfg) -> StreamSpec:
    """spec_of a stream that has been checked already (the plan parsed it naming the file),
    kept per distinct stream."""
    return _spec_cached(cfg.model_dump_json(by_alias=True, exclude_none=True))


# ----------------------------------------------------------------------------- the draw

def stream_rng(seed: int, realization: int) -> np.random.Generator:
    """The generator of realisation ``realization``'s stream: child ``realization`` of
    SeedSequence([seed, STREAM_DOMAIN]), as roughness.road_seed hands out a road's."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), STREAM_DOMAIN],
                                                        spawn_key=(int(realization),)))


def draw(spec: StreamSpec, rng: np.random.Generator,
         cap: int = STREAM_VEHICLES_LIMIT) -> Draw:
    """The vehicles of one stream realisation (Draw). The entries come from one child of
    ``rng`` per direction, the vehicles' attributes from a third. At most ``cap``
    vehicles are drawn: a stream with more is returned with ``over`` set (refused)."""
    plus, minus, attrs = rng.spawn(3)
    times, dirs = [], []
    for d in spec.directions:
        t = _entries(spec, plus if d > 0 else minus, cap + 1)
        times.append(t)
        dirs.append(np.full(t.size, d, dtype=np.int64))
    t, direction = np.concatenate(times), np.concatenate(dirs)
    order = np.argsort(t, kind="stable")  # (+x before -x at equal times)
    t, direction = t[order] - t[order[0]], direction[order]
    keep = t.size if spec.count is None else spec.count
    if spec.duration is not None:
        keep = int(np.searchsorted(t, spec.duration, side="left"))
    over = keep > cap
    n = min(keep, cap)
    t, direction = t[:n], direction[:n]
    u = attrs.random((n, 3))  # row k: vehicle k's type, weight and speed
    shares = np.cumsum([m.share for m in spec.mix])
    kind = np.minimum(np.searchsorted(shares / shares[-1], u[:, 0], side="right"),
                      len(spec.mix) - 1)
    weight, speed = np.empty(n), np.empty(n)
    for j, m in enumerate(spec.mix):
        at = kind == j
        weight[at] = _values(m.weight, u[at, 1])
        speed[at] = _values(m.speed_kmh, u[at, 2])
    if not (speed > 0).all():  # (a truncation's end rounded onto 0)
        raise ValueError("a drawn speed is not above 0 km/h")
    return Draw(t, direction, kind.astype(np.int64), weight, speed, over)


def _values(value, u: np.ndarray) -> np.ndarray:
    """A number for every u, or the distribution's draws at u (its inverse CDF)."""
    return np.full(u.size, value) if isinstance(value, float) else value.ppf(u)


def _entries(spec: StreamSpec, rng: np.random.Generator, cap: int) -> np.ndarray:
    """Entry times [s] of one direction from t = 0: the first ``spec.count`` (a count
    stream), or all up to ``spec.duration`` after the first; at most ``cap``. Headways are
    drawn CHUNK at a time (a duration stream), so the times do not depend on ``cap``."""
    if spec.count is not None:
        return np.cumsum(_headways(spec, rng, min(spec.count, cap)))
    t = np.cumsum(_headways(spec, rng, CHUNK))
    while t[-1] < t[0] + spec.duration and t.size < cap:
        t = np.concatenate([t, t[-1] + np.cumsum(_headways(spec, rng, CHUNK))])
    return t


def _headways(spec: StreamSpec, rng: np.random.Generator, n: int) -> np.ndarray:
    """n headways [s]: min_gap plus an exponential time (free flow), or constant."""
    if spec.headway == "constant":
        return np.full(n, spec.mean_headway)
    return spec.min_gap + rng.exponential(spec.mean_headway - spec.min_gap, n)


# ------------------------------------------------------------------- the drawn vehicles

def scaled(vehicle, scale: float, plate_mass: float):
    """The vehicle with its own masses (and so its weight and static loads) times
    ``scale``; the pavement's contact plates (``plate_mass`` [kg] on each spring contact's
    DOF of a spring_damper pavement) keep theirs. Stiffnesses and dampers are unchanged.
    scale = 1 is the vehicle itself."""
    if scale == 1.0:
        return vehicle
    plates = ([c.dof for c in vehicle.contacts if c.kind == SPRING and c.dof >= 0]
              if vehicle.pavement != "rigid" else [])
    M, f = vehicle.mass * scale, vehicle.gravity_load * scale
    for i in plates:  # a plate's mass back to its own (a moving mass shares its DOF)
        M[i, i] += (1.0 - scale) * plate_mass
        f[i] += (1.0 - scale) * plate_mass * G
    contacts = []
    for c in vehicle.contacts:
        if c.kind == RIGID:
            contacts.append(replace(c, mass=c.mass * scale, weight=c.weight * scale,
                                    static_load=c.static_load * scale,
                                    static_tire_load=c.static_tire_load * scale))
            continue
        own = c.static_load - (plate_mass * G if c.dof in plates else 0.0)  # the tyre's
        contacts.append(replace(c, static_load=c.static_load + (scale - 1.0) * own,
                                static_tire_load=c.static_tire_load + (scale - 1.0) * own))
    return replace(vehicle, mass=M, gravity_load=f, contacts=tuple(contacts))


def extent(vehicle) -> float:
    """Distance [m] from the front edge of the leading patch to the rear edge of the last."""
    a0 = vehicle.contacts[0].length
    return 0.5 * a0 + max(c.offset + 0.5 * c.length for c in vehicle.contacts)


def items_of(d: Draw, vehicles: list, plate_mass: float, motions=None) -> list:
    """The drawn vehicles as core/traffic.TrafficVehicle (``vehicles``: each mix entry's
    vehicle, unscaled; ``motions``: each entry's (acceleration [m/s²], brake_at [m]),
    None: constant speed)."""
    motions = motions or [(0.0, 0.0)] * len(vehicles)
    return [TrafficVehicle(scaled(vehicles[k], float(w), plate_mass), float(v) / 3.6,
                           int(s), float(t), 0.0, *motions[k])
            for t, s, k, w, v in zip(d.entry_time, d.direction, d.type, d.weight_scale,
                                     d.speed_kmh)]


def deck_times(d: Draw, extents: np.ndarray, approach: float, length: float):
    """(on, off) [s] of each drawn vehicle: when its front patch reaches the deck after
    the common run-up ``approach`` [m], and when its last patch has left the deck of
    ``length`` [m] (extents: each mix entry's extent [m])."""
    v = d.speed_kmh / 3.6
    on = d.entry_time + approach / v
    return on, on + (length + extents[d.type]) / v


def most_on_deck(on: np.ndarray, off: np.ndarray) -> int:
    """The most vehicles with a patch on the deck at one time: at each arrival, those
    arrived so far less those gone (a vehicle leaving as another arrives is gone)."""
    if on.size == 0:
        return 0
    starts, ends = np.sort(on), np.sort(off)
    here = np.arange(1, on.size + 1) - np.searchsorted(ends, starts, side="right")
    return int(here.max())


def check_count(d: Draw, where: str) -> None:
    """CaseError where a realisation (``where`` names it) holds more vehicles than one
    scenario may."""
    if d.over:
        raise CaseError(stream_limit_text(
            f"{where}: stream.duration, stream.flow_per_hour: the stream draws more than "
            f"{STREAM_VEHICLES_LIMIT} vehicles"))
