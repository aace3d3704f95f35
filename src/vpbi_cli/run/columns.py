"""The column contract of the results files: every column of summary.parquet and
histories.parquet with its unit (SI, as stored and in the Parquet field metadata), its label
and display unit for figures, and a description (docs/results.md lists the same).

The store, the report and the plots read names, units and labels from here only. Metric
columns come from the metrics that declare them (core/metrics); the axis columns of a sweep
take the unit of the case key they set (study/schema.key_unit).

Suffixes: vehicle k ≥ 2 of a [[traffic]] case adds ``_v{k}``; in histories axle j ≥ 2 of a
vehicle adds ``_a{j}`` (after the vehicle's suffix); output point columns carry the point's
label ("midspan", "span2_mid", "x12p5" for x = 12.5 m).
"""

from __future__ import annotations

import re

from ..core.contracts import KN, KNM, MM, Column, column
from ..core.metrics import all_columns
from ..study.grid import key_unit



SUMMARY_FIXED = (
    column("case_id", "-", "case id", "scenario number, consecutive: grid point by grid point, "
       "realisations within"),
    column("realization", "-", "road realisation", "0-based realisation of the road at this grid "
       "point: its phases come from SeedSequence(roughness.seed).spawn(...)[realization], the "
       "same road at every grid point (a [stream] draws its vehicles for it too: "
       "vehicles.parquet)"),
    column("speed", "m/s", "speed", "vehicle speed (of vehicle 1 in a [[traffic]] case); "
       "left out when a speed axis holds it (speed_kmh, vehicle.speed_kmh, ...)"),
    column("span", "m", "span", "bridge length (sum of spans of a continuous bridge)"),
    column("dt", "s", "time step", "time step used (after \"auto\")"),
    column("modes", "-", "bridge modes", "bridge modes used (after \"auto\")"),
    column("pavement_stiffness", "N/m^3", "pavement stiffness K_p", "K_p per unit contact area "
       "(NaN on a rigid pavement); left out when a Kp or pavement.stiffness axis holds it"),
    column("pavement_damping", "N s/m^3", "pavement damping C_p", "C_p per unit contact area "
       "(NaN on a rigid pavement); left out when a Cp or pavement.damping axis holds it"),
    column("status", "-", "status", "\"ok\" or \"failed: <reason>\""),
)

# a [stream] scenario's own columns (study/stream.py), after the fixed ones
STREAM = (
    column("n_vehicles", "-", "vehicles", "vehicles of the scenario's stream realisation "
       "(its rows in vehicles.parquet)"),
    column("max_vehicles_on_deck", "-", "most vehicles on the deck", "the most vehicles with "
       "a patch on the deck at one time over the run"),
    column("stream_span", "s", "stream time span", "time from the first vehicle's entry to "
       "the last's"),
)
STREAM_NAMES = tuple(c.name for c in STREAM)

# vehicles.parquet: the drawn vehicles of every [stream] scenario, one row each
VEHICLES = (
    column("case_id", "-", "case id", "the scenario (summary.parquet)"),
    column("realization", "-", "realisation", "the scenario's realisation: its stream came "
       "from child realization of SeedSequence([stream.seed, 0x5354524D])"),
    column("entry_time", "s", "entry time", "when the vehicle's front patch reaches its entry "
       "support, after the common run-up (the first vehicle: 0)"),
    column("direction", "-", "direction", "+1: enters at x = 0 (\"+x\"), -1: at the far end "
       "(\"-x\")"),
    column("type", "-", "mix entry", "0-based index of its [[stream.mix]] entry"),
    column("weight_scale", "-", "weight scale", "factor on the entry's own masses (not the "
       "pavement's contact plates)"),
    column("speed_kmh", "km/h", "speed", "the vehicle's speed"),
)

# what each scenario fills in besides its ids and axes and before its metrics, in this order
# (the order of summary.parquet's columns)
SUMMARY_FIXED_NAMES = tuple(c.name for c in SUMMARY_FIXED[2:-1])

# sweep axes that hold a fixed column's quantity, in the unit the case file gives it: with
# one of them among the axes the summary leaves that fixed column out (one column per
# quantity; a speed_kmh axis is the speed, a Kp axis the pavement stiffness)
SAME_AS_FIXED = {
    "speed_kmh": "speed", "vehicle.speed_kmh": "speed", "vehicle.speed": "speed",
    "traffic[0].speed_kmh": "speed", "traffic[0].speed": "speed",
    "traffic[*].speed_kmh": "speed", "traffic[*].speed": "speed",
    "bridge.span": "span",
    "Kp": "pavement_stiffness", "pavement.stiffness": "pavement_stiffness",
    "Cp": "pavement_damping", "pavement.damping": "pavement_damping",
}


def fixed_names(axis_names) -> tuple:
    """The fixed columns a summary row of these axes holds: SUMMARY_FIXED_NAMES less those
    an axis column already holds (an axis of the same name, or SAME_AS_FIXED)."""
    held = {SAME_AS_FIXED.get(a, a) for a in axis_names}
    return tuple(k for k in SUMMARY_FIXED_NAMES if k not in held)

# axis columns of the sweep shorthands (others take the unit of their case key)
AXES = {
    "span": column("span", "m", "span", "swept bridge span"),
    "speed": column("speed", "m/s", "speed", "swept speed"),
    "speed_kmh": column("speed_kmh", "km/h", "speed", "swept speed"),
    "contact_length": column("contact_length", "m", "contact length", "tyre patch along travel"),
    "contact_width": column("contact_width", "m", "contact width", "tyre patch across travel"),
    "Kp": column("Kp", "N/m^3", "pavement stiffness K_p", "swept K_p"),
    "Cp": column("Cp", "N s/m^3", "pavement damping C_p", "swept C_p"),
}

HISTORY = (
    column("case_id", "-", "case id", "the scenario (summary.parquet)"),
    column("t", "s", "time", "time from the start of the run-up"),
    column("x", "m", "vehicle position", "position of vehicle 1's leading contact (0: the entry "
       "support)"),
    column("{point}_displacement", "m", "deflection", "deck deflection at the point", MM,
       "point"),
    column("{point}_velocity", "m/s", "deck velocity", "deck velocity at the point",
       ("mm/s", 1e3), "point"),
    column("{point}_acceleration", "m/s^2", "deck acceleration", "deck acceleration at the "
       "point (modes up to the cut-off)", None, "point"),
    column("{point}_moment", "N m", "bending moment", "sagging moment at the point",
       KNM, "point"),
    column("body_displacement", "m", "body displacement", "vehicle body displacement", MM,
       "vehicle"),
    column("body_acceleration", "m/s^2", "body acceleration", "vehicle body acceleration", None,
       "vehicle"),
    column("tire_force", "N", "tyre force", "tyre force of the axle (0 off the road)", KN,
       "axle"),
    column("pavement_force", "N", "pavement force", "force of the contact on the deck", KN,
       "axle"),
    column("pavement_deformation", "m", "pavement deformation", "pavement compression under "
       "the tyre (NaN on a rigid pavement)", MM, "axle"),
    column("axle_acceleration", "m/s^2", "axle acceleration", "vertical acceleration of the "
       "axle (unsprung mass), downward positive (NaN for a vehicle without axles: moving "
       "force, moving mass, sprung mass)", None, "axle"),
)

_PARTS = {"traffic": "vehicle", "layers": "layer", "axles": "axle", "bodies": "body",
          "hinges": "hinge", "damage": "damage zone"}


def axis_column(name: str) -> Column:
    """The Column of a sweep axis: a shorthand's, or for a swept key path its unit from the
    schema and a label in words ("traffic[1].speed_kmh" -> "vehicle 2 speed [km/h]")."""
    if name in AXES:
        return AXES[name]
    where, every = [], False
    for part in name.split(".")[:-1]:
        m = re.fullmatch(r"(\w+)\[(\d+|\*)\]", part)
        if m and m.group(2) == "*":
            every = every or m.group(1)
        elif m:
            where.append(f"{_PARTS.get(m.group(1), m.group(1))} {int(m.group(2)) + 1}")
    parts = name.split(".")
    key = parts[-1]
    words = {"speed_kmh": "speed", "Kp": "K_p", "Cp": "C_p"}.get(key, key.replace("_", " "))
    section = re.sub(r"\[.*\]", "", parts[0])
    if not where and len(parts) > 1 and section not in ("vehicle", "traffic"):
        words = f"{section} {words}"  # "roughness class", "pavement model"
    label = " ".join(where + [words])
    if every:
        label += f" (every {_PARTS.get(every, every)})"
    return Column(name, key_unit(name), label, f"swept case key {name}")


_SUFFIX = re.compile(r"^(?P<base>.+?)(?P<v>_v\d+)?(?P<a>_a\d+)?$")


def summary_columns() -> list:
    """The summary's fixed, stream and metric columns (templates for per-point ones)."""
    return list(SUMMARY_FIXED) + list(STREAM) + all_columns()


def table_columns(kind: str) -> list:
    """The Columns of a results table: "summary", "history" or "vehicles"."""
    return {"summary": summary_columns, "history": lambda: list(HISTORY),
            "vehicles": lambda: list(VEHICLES)}[kind]()


def find(name: str, kind: str = "summary") -> Column | None:
    """The Column of a results column name (suffixes and point labels resolved): the
    column itself for a plain name, the template's Column, renamed, otherwise."""
    cols = table_columns(kind)
    for c in cols:
        if c.name == name:
            return c
    m = _SUFFIX.match(name)
    base, v, a = m.group("base"), m.group("v"), m.group("a")
    for c in cols:
        if "{point}" in c.name and (v is None and a is None):
            pat = "^" + re.escape(c.name).replace(r"\{point\}", "(?P<p>.+)") + "$"
            pm = re.match(pat, name)
            if pm:
                return _renamed(c, name, f" at {point_words(pm.group('p'))}")
        if c.name == base and c.per in ("vehicle", "axle") and (v or a):
            where = (f" vehicle {v[2:]}" if v else "") + (f" axle {a[2:]}" if a else "")
            return _renamed(c, name, f" ({where.strip()})")
    if name in AXES or "." in name:
        return axis_column(name)
    return None


def part_words(name: str) -> str:
    """Which vehicle and axle a history column belongs to: 'tire_force_v2_a3' -> 'vehicle 2,
    axle 3', 'tire_force' -> 'axle 1', 'body_acceleration_v2' -> 'vehicle 2', '' for a
    column of the deck."""
    c = find(_SUFFIX.match(name).group("base"), "history")
    if c is None or c.per not in ("vehicle", "axle"):
        return ""
    m = _SUFFIX.match(name)
    vehicle = f"vehicle {m.group('v')[2:]}" if m.group("v") else ""
    axle = f"axle {m.group('a')[2:] if m.group('a') else 1}" if c.per == "axle" else ""
    return ", ".join(w for w in (vehicle, axle) if w) or "vehicle 1"


def history_base(name: str) -> str:
    """A history column's name without its vehicle and axle suffixes."""
    return _SUFFIX.match(name).group("base")


def point_words(label: str) -> str:
    """'midspan' -> 'mid-span', 'span2_mid' -> 'mid-span 2', 'x12p5' -> 'x = 12.5 m'."""
    if label == "midspan":
        return "mid-span"
    m = re.fullmatch(r"span(\d+)_mid", label)
    if m:
        return f"mid-span {m.group(1)}"
    m = re.fullmatch(r"x(m?)([0-9p.e+-]+)", label)
    if m:
        return f"x = {'-' if m.group(1) else ''}{m.group(2).replace('p', '.')} m"
    return label


def _renamed(c: Column, name: str, where: str) -> Column:
    return Column(name, c.unit, c.label + where, c.description, c.display_unit,
                  c.display_scale, "scenario", c.converges)


def unit(name: str, kind: str = "summary") -> str | None:
    c = find(name, kind)
    return c.unit if c is not None else None


def label(name: str, kind: str = "summary") -> tuple:
    """(axis label 'label [display unit]', display scale) for figures and tables."""
    c = find(name, kind)
    if c is None:
        return name.replace("_", " ") + " [-]", 1.0
    return f"{c.label} [{pretty(c.shown_unit)}]", c.display_scale


def pretty(u: str) -> str:
    return u.replace("^2", "²").replace("^3", "³").replace(" ", "·") if u != "-" else "-"


def history_name(channel: str, groups) -> str | None:
    """The histories.parquet name of a kernel channel (None: not written). groups:
    ((k, contact indices), ...) of the scenario's vehicles."""
    m = re.match(r"^(tire_force|contact_force|pavement_deformation|axle_acceleration)_(\d+)$",
                 channel)
    if m:
        i = int(m.group(2))
        for k, idx in groups:
            if i in idx:
                j = idx.index(i) + 1
                base = "pavement_force" if m.group(1) == "contact_force" else m.group(1)
                return base + (f"_v{k}" if k > 1 else "") + (f"_a{j}" if j > 1 else "")
    if channel.startswith("contact_deflection_"):
        return None  # the spring's compression: pavement_deformation where it is one
    return channel


def summary_units(axis_names) -> dict:
    """{column: unit} of the fixed and axis columns (metric columns: ``unit``)."""
    held = set(SUMMARY_FIXED_NAMES) - set(fixed_names(axis_names))
    out = {c.name: c.unit for c in SUMMARY_FIXED if c.name not in held}
    out.update({a: axis_column(a).unit for a in axis_names})
    return out


def is_metric(name: str) -> bool:
    """A summary column a metric computes (not a fixed, axis or unknown one)."""
    fixed = {f.name for f in SUMMARY_FIXED} | set(STREAM_NAMES)
    return name not in fixed and name not in AXES and "." not in name and \
        find(name) is not None


def markdown_table(kind: str = "summary") -> str:
    """docs/results.md's table of a results file, from this contract
    (``python -m vpbi_cli.run.columns summary|history`` prints it)."""
    from ..core.metrics import METRICS, is_default

    cols = table_columns(kind)
    optional = {c.name: m.name for m in METRICS.values() if not is_default(m)
                for c in m.columns}
    lines = ["| column | unit | per | meaning |", "|---|---|---|---|"]
    per = {"scenario": "", "vehicle": "vehicle (`_v2`...)", "point": "output point",
           "axle": "vehicle, axle (`_a2`...)"}
    for c in cols:
        unit = pretty(c.unit).replace("·", " ")
        extra = (f" (with `output.metrics = [\"{optional[c.name]}\"]`)"
                 if c.name in optional else "")
        lines.append(f"| `{c.name}` | {unit if unit != '-' else '–'} | {per[c.per]} | "
                     f"{c.label}: {c.description}{extra} |")
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    print(markdown_table(sys.argv[1] if len(sys.argv) > 1 else "summary"))
