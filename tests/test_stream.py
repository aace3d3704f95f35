"""Issue 34 item 2: random traffic streams ([stream]). The draw's statistics (headways,
shares, weights), its seeding, the stream against the same vehicles written as [vehicle]
or [[traffic]], the vehicles table through a kill and a resume, and bad input."""

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from scipy import stats

from conftest import Interrupt, interrupt_after, invoke, write

from vpbi_cli.run.executor import run_plan
from vpbi_cli.run.plan import make_plan
from vpbi_cli.run.store import ResultStore
from vpbi_cli.study.schema import STREAM_VEHICLES_LIMIT, StreamCfg, load_case
from vpbi_cli.study.stream import draw, most_on_deck, spec_of, stream_rng

ROOT = Path(__file__).resolve().parents[1]
SEEDS = range(200)  # the fixed seed set of the statistical tests

BASE = """
[study]
name = "st"
[bridge]
span = 20.0
modes = 4
[roughness]
class = "A"
realizations = 2
[output]
histories = false
"""

QUARTER = 'preset = "quarter_truck"\n'


def _spec(**keys):
    keys.setdefault("mix", [{"preset": "quarter_truck", "share": 1.0, "speed_kmh": 80.0}])
    keys.setdefault("flow_per_hour", 600.0)
    return spec_of(StreamCfg.model_validate(keys), "case.toml")


def _stream(extra: str, mix: str = f"[[stream.mix]]\n{QUARTER}share = 1.0\nspeed_kmh = 72.0\n"):
    return BASE + "[stream]\n" + extra + mix


def _run(tmp_path, text, name, **kw):
    out = tmp_path / name
    run_plan(make_plan(load_case(write(tmp_path, text, name + ".toml"))), out, **kw)
    return out


def _summary(out):
    return pq.read_table(out / "summary.parquet").to_pandas()


def _peaks(row) -> dict:
    """The response columns of a summary row (what a stream and its vehicles share)."""
    skip = {"case_id", "realization", "status", "n_vehicles", "max_vehicles_on_deck",
            "stream_span"}
    return {k: v for k, v in row.items() if k not in skip and isinstance(v, float)}


def _same_peaks(a: dict, b: dict, rtol=1e-9):
    assert a.keys() == b.keys()
    for k in a:
        assert a[k] == pytest.approx(b[k], rel=rtol, abs=1e-300, nan_ok=True), k


# ------------------------------------------------------------------------- the draw

def test_free_flow_headways_are_exponential_beyond_min_gap():
    spec = _spec(duration=3600.0, flow_per_hour=720.0, min_gap=1.5)
    pooled, p_values = [], []
    for seed in SEEDS:
        d = draw(spec, stream_rng(seed, 0), cap=10**5)
        gaps = np.diff(d.entry_time)
        assert gaps.min() >= 1.5 - 1e-12
        p_values.append(stats.kstest(gaps - 1.5, "expon", args=(0, 5.0 - 1.5)).pvalue)
        pooled.append(gaps - 1.5)
    pooled = np.concatenate(pooled)
    assert stats.kstest(pooled, "expon", args=(0, 3.5)).pvalue > 1e-3
    # each seed's own test: its p-values are uniform when the law is right
    assert stats.kstest(p_values, "uniform").pvalue > 1e-3
    # about flow x duration vehicles a seed (Poisson-like counts)
    assert pooled.size / len(SEEDS) == pytest.approx(720, rel=0.02)


def test_mix_shares_and_weights_are_reproduced():
    mix = [{"preset": "quarter_truck", "share": 0.7, "speed_kmh": 80.0,
            "gross_weight": {"dist": "truncnorm", "a": -2, "b": 2, "loc": 1.0,
                             "scale": 0.15}},
           {"model": "moving_force", "share": 0.3,
            "speed_kmh": {"dist": "norm", "loc": 90, "scale": 5}}]
    spec = _spec(duration=3600.0, flow_per_hour=500.0, direction="both", mix=mix)
    kinds, weights, speeds = [], [], []
    for seed in SEEDS[:50]:
        d = draw(spec, stream_rng(seed, 0), cap=10**5)
        kinds.append(d.type)
        weights.append(d.weight_scale[d.type == 0])
        speeds.append(d.speed_kmh[d.type == 1])
        assert set(d.direction.tolist()) == {1, -1}
        assert (d.weight_scale[d.type == 1] == 1.0).all()
        assert (d.speed_kmh[d.type == 0] == 80.0).all()
    kinds = np.concatenate(kinds)
    n, k = kinds.size, int((kinds == 0).sum())
    sigma = np.sqrt(n * 0.7 * 0.3)
    assert abs(k - 0.7 * n) < 4.5 * sigma  # a binomial count within 4.5 sigma
    w = np.concatenate(weights)
    assert stats.kstest(w, "truncnorm", args=(-2, 2, 1.0, 0.15)).pvalue > 1e-3
    assert 0.7 <= w.min() and w.max() <= 1.3
    assert stats.kstest(np.concatenate(speeds), "norm", args=(90, 5)).pvalue > 1e-3


def test_counts_directions_and_the_first_entry():
    d = draw(_spec(vehicles=7, direction="both"), stream_rng(3, 0))
    assert len(d) == 7 and d.entry_time[0] == 0.0 and (np.diff(d.entry_time) >= 0).all()
    one = draw(_spec(vehicles=1, direction="-x"), stream_rng(3, 0))
    assert one.entry_time.tolist() == [0.0] and one.direction.tolist() == [-1]
    const = draw(_spec(vehicles=3, headway="constant", flow_per_hour=1800.0),
                 stream_rng(0, 5))
    assert const.entry_time.tolist() == [0.0, 2.0, 4.0]


def test_each_realisation_draws_its_own_stream_apart_from_the_road():
    spec = _spec(vehicles=5, direction="both",
                 mix=[{"preset": "quarter_truck", "share": 1.0,
                       "speed_kmh": {"dist": "uniform", "loc": 60, "scale": 40}}])
    a, b = draw(spec, stream_rng(1, 0)), draw(spec, stream_rng(1, 1))
    again = draw(spec, stream_rng(1, 0))
    assert not np.array_equal(a.speed_kmh, b.speed_kmh)
    assert np.array_equal(a.entry_time, again.entry_time)
    assert np.array_equal(a.speed_kmh, again.speed_kmh)
    # the road of (seed 1, realisation 0) draws from SeedSequence(1).spawn(...)[0]: not
    # the numbers of the stream with the same seed and realisation
    road = np.random.default_rng(np.random.SeedSequence(1, spawn_key=(0,)))
    assert not np.allclose(road.spawn(3)[2].random((5, 3))[:, 2] * 40 + 60, a.speed_kmh)


def test_a_vehicles_attributes_do_not_depend_on_the_flow():
    mix = [{"preset": "quarter_truck", "share": 0.5, "speed_kmh": 80.0},
           {"model": "moving_force", "share": 0.5,
            "speed_kmh": {"dist": "norm", "loc": 90, "scale": 5}}]
    slow = draw(_spec(vehicles=6, flow_per_hour=300.0, mix=mix), stream_rng(4, 2))
    fast = draw(_spec(vehicles=6, flow_per_hour=1200.0, mix=mix), stream_rng(4, 2))
    assert np.array_equal(slow.type, fast.type)
    assert np.array_equal(slow.speed_kmh, fast.speed_kmh)
    assert not np.array_equal(slow.entry_time, fast.entry_time)


def test_most_on_deck_counts_overlapping_crossings():
    on, off = np.array([0.0, 1.0, 1.5, 5.0]), np.array([2.0, 3.0, 2.5, 6.0])
    assert most_on_deck(on, off) == 3
    assert most_on_deck(np.array([0.0, 2.0]), np.array([2.0, 3.0])) == 1  # one leaves as
    assert most_on_deck(np.zeros(0), np.zeros(0)) == 0                     # the next comes


@pytest.mark.parametrize("make", ["five_axle", "quarter_rigid", "moving_mass", "force"])
def test_a_scaled_vehicle_is_the_vehicle_built_with_its_masses_scaled(make):
    from dataclasses import replace

    from vpbi_cli.core import vehicles as V
    from vpbi_cli.core.planar import five_axle_parts, planar_vehicle
    from vpbi_cli.study.stream import scaled

    pave = dict(pavement="spring_damper", pavement_stiffness=1.27e10, pavement_damping=5e7,
                contact_length=0.2, contact_width=0.2, contact_mass=9.6)
    s = 1.2
    if make == "five_axle":
        bodies, axles, hinges = five_axle_parts()

        def build(k):
            return planar_vehicle([replace(b, mass=k * b.mass, pitch_inertia=k * b.pitch_inertia)
                                   for b in bodies], [replace(a, mass=k * a.mass) for a in axles],
                                  hinges, **pave)
    elif make == "quarter_rigid":
        def build(k):
            return V.quarter_car(4500.0 * k, 650.0 * k, 5.7e5, 2.1e4, 3e6, pavement="rigid")
    elif make == "moving_mass":
        def build(k):
            return V.moving_mass(5150.0 * k, **pave)
    else:
        def build(k):
            return V.moving_force(5150.0 * k)
    got, want = scaled(build(1.0), s, 9.6), build(s)
    for name in ("mass", "damping", "stiffness", "gravity_load"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=1e-12,
                                   atol=1e-9, err_msg=name)
    for a, b in zip(got.contacts, want.contacts):
        for key in ("mass", "weight", "static_load", "static_tire_load", "stiffness"):
            assert getattr(a, key) == pytest.approx(getattr(b, key), rel=1e-12), key
    assert scaled(want, 1.0, 9.6) is want


# -------------------------------------------------------- the stream against its vehicles

def test_a_stream_of_one_vehicle_is_that_vehicle(tmp_path):
    stream = _run(tmp_path, _stream("vehicles = 1\nflow_per_hour = 600\n"), "s")
    alone = _run(tmp_path, BASE + "[vehicle]\n" + QUARTER + "speed_kmh = 72.0\n", "v")
    s, v = _summary(stream), _summary(alone)
    assert (s["status"] == "ok").all() and len(s) == 2
    assert s["n_vehicles"].tolist() == [1, 1] and s["stream_span"].tolist() == [0.0, 0.0]
    assert s["max_vehicles_on_deck"].tolist() == [1, 1]
    for i in range(2):
        _same_peaks(_peaks(s.iloc[i].to_dict()), _peaks(v.iloc[i].to_dict()))
    cars = pq.read_table(stream / "vehicles.parquet").to_pandas()
    assert cars[["case_id", "realization", "entry_time", "direction", "type", "weight_scale",
                 "speed_kmh"]].values.tolist() == [[0, 0, 0.0, 1, 0, 1.0, 72.0],
                                                   [1, 1, 0.0, 1, 0, 1.0, 72.0]]


def test_a_weight_scale_is_the_vehicle_with_its_masses_scaled(tmp_path):
    mix = f"[[stream.mix]]\n{QUARTER}share = 1.0\nspeed_kmh = 72.0\ngross_weight = 1.25\n"
    stream = _run(tmp_path, _stream("vehicles = 1\nflow_per_hour = 600\n", mix), "s")
    heavy = _run(tmp_path, BASE + "[vehicle]\n" + QUARTER + "speed_kmh = 72.0\n"
                 "body_mass = 5625.0\naxle_mass = 812.5\n", "v")  # 4500 and 650 x 1.25
    s, v = _summary(stream), _summary(heavy)
    for i in range(2):
        _same_peaks(_peaks(s.iloc[i].to_dict()), _peaks(v.iloc[i].to_dict()))


@pytest.mark.parametrize("direction", ["+x", "both"])
def test_two_vehicles_at_a_fixed_gap_are_the_same_pair_as_traffic(tmp_path, direction):
    stream = _run(tmp_path, _stream(f"vehicles = 2\nflow_per_hour = 1800\nheadway = "
                                    f"\"constant\"\ndirection = \"{direction}\"\n"), "s")
    second = 'direction = "-x"\nentry_time = 0.0' if direction == "both" else \
        "entry_time = 2.0"
    pair = _run(tmp_path, BASE + f"[[traffic]]\n{QUARTER}speed_kmh = 72.0\n"
                f"[[traffic]]\n{QUARTER}speed_kmh = 72.0\n{second}\n", "t")
    s, t = _summary(stream), _summary(pair)
    assert s["n_vehicles"].tolist() == [2, 2]
    assert s["stream_span"].tolist() == [2.0 if direction == "+x" else 0.0] * 2
    for i in range(2):
        row = t.iloc[i].to_dict()
        # the traffic's vehicle 2 columns: the stream's are the worse of the two
        for k in [k for k in row if k.endswith("_v2")]:
            base, two = k[:-3], row.pop(k)
            row[base] = min(row[base], two) if base.startswith("min_") else \
                max(row[base], two)
        _same_peaks(_peaks(s.iloc[i].to_dict()), _peaks(row))


# ------------------------------------------------------------------ the vehicles table

SWEPT = BASE + """[solver]
dt = 0.002
approach_length = 40.0
[stream]
vehicles = 3
flow_per_hour = 900
direction = "both"
[[stream.mix]]
preset = "quarter_truck"
share = 0.5
speed_kmh = {dist = "uniform", loc = 60, scale = 30}
[[stream.mix]]
model = "moving_force"
share = 0.5
speed_kmh = 80.0
[sweep]
"stream.flow_per_hour" = [600, 1200, 2400]
"""


def test_the_vehicles_table_survives_a_kill_and_a_resume(tmp_path):
    ref = _run(tmp_path, SWEPT, "ref", batch_size=1)
    p = write(tmp_path, SWEPT, "k.toml")
    out = tmp_path / "k"
    with pytest.raises(Interrupt):
        run_plan(make_plan(load_case(p)), out, batch_size=1, progress=interrupt_after(3))
    store = ResultStore(out)
    done = json.loads((out / "manifest.json").read_text())["batches_done"]
    assert len(done) >= 3 and store.part_path("vehicles", done[0]).exists()
    data = bytearray(store.part_path("vehicles", done[0]).read_bytes())
    data[len(data) // 2] ^= 0x5A  # a flipped byte: that batch is solved again
    store.part_path("vehicles", done[0]).write_bytes(bytes(data))
    r = invoke("run", p, "--out", out, "--resume", "-q", "--json")
    assert r.exit_code == 0, r.stderr
    assert json.loads(r.stdout)["skipped_batches"] == len(done) - 1
    for name in ("summary.parquet", "vehicles.parquet"):
        assert pq.read_table(out / name).equals(pq.read_table(ref / name)), name
    cars = pq.read_table(ref / "vehicles.parquet").to_pandas()
    s = _summary(ref)
    assert cars.groupby("case_id").size().tolist() == s["n_vehicles"].tolist()
    assert not (out / "parts").exists()
    man = json.loads((out / "manifest.json").read_text())
    assert man["rows"]["vehicles"] == len(cars) == 18
    # the same realisation draws the same vehicles at every flow (common random numbers)
    drawn = {c: g[["type", "speed_kmh"]].values.tolist() for c, g in cars.groupby("case_id")}
    for _, g in s.groupby("realization"):
        first, *others = g["case_id"].tolist()
        assert all(drawn[c] == drawn[first] for c in others)


def test_streams_do_not_depend_on_the_batch_size_or_the_executor(tmp_path):
    one = _run(tmp_path, SWEPT, "one", batch_size=6)
    many = _run(tmp_path, SWEPT, "many", batch_size=1, workers=2)
    for name in ("summary.parquet", "vehicles.parquet"):
        assert pq.read_table(one / name).equals(pq.read_table(many / name)), name


def test_the_json_schema_has_a_mix_entry_as_the_file_writes_it():
    from vpbi_cli.study.schema import case_json_schema

    mix = case_json_schema()["$defs"]["MixEntry"]
    assert {"preset", "model", "axles", "share", "gross_weight", "speed_kmh"} <= \
        set(mix["properties"])
    assert "vehicle" not in mix["properties"] and "speed" not in mix["properties"]
    assert sorted(mix["required"]) == ["share", "speed_kmh"]


def test_an_event_reruns_alone_from_its_row(tmp_path):
    out = _run(tmp_path, SWEPT, "ref")
    cars = pq.read_table(out / "vehicles.parquet").to_pandas()
    first = cars[cars.case_id == 0]
    entries = "".join(
        f"[[traffic]]\n" + (QUARTER if k == 0 else 'model = "moving_force"\n')
        + f"speed_kmh = {v!r}\ndirection = \"{'+x' if d > 0 else '-x'}\"\n"
        f"entry_time = {t!r}\n" for t, d, k, v in
        first[["entry_time", "direction", "type", "speed_kmh"]].values.tolist())
    text = SWEPT.split("[stream]")[0].replace("realizations = 2", "realizations = 1")
    alone = _run(tmp_path, text + entries, "alone")
    s, a = _summary(out).iloc[0].to_dict(), _summary(alone).iloc[0].to_dict()
    for k in ("max_midspan_displacement", "max_midspan_moment", "daf"):
        assert s[k] == pytest.approx(a[k], rel=1e-9), k


# ---------------------------------------------------------------------- the shipped case

def test_the_shipped_stream_case_runs(tmp_path):
    case = ROOT / "cases" / "stream_two_way.toml"
    r = invoke("run", case, "--out", tmp_path / "o", "-q")
    assert r.exit_code == 0, r.stderr
    s = _summary(tmp_path / "o")
    cars = pq.read_table(tmp_path / "o" / "vehicles.parquet").to_pandas()
    assert (s["status"] == "ok").all()
    assert set(cars["direction"]) == {1, -1} and cars["type"].nunique() > 1
    assert cars.groupby("case_id").size().tolist() == s["n_vehicles"].tolist()
    assert (s["max_vehicles_on_deck"] >= 1).all()


# --------------------------------------------------------------------------- bad input

MIX = f"[[stream.mix]]\n{QUARTER}share = 1.0\nspeed_kmh = 72.0\n"


@pytest.mark.parametrize("stream, mix, expect", [
    ("vehicles = 2\nflow_per_hour = 600\n",
     f"[[stream.mix]]\n{QUARTER}share = 1.0\nspeed_kmh = {{dist = \"nrom\", loc = 80}}\n",
     "stream.mix[0].speed_kmh.dist: 'nrom' is not a distribution of scipy.stats"),
    ("vehicles = 2\nflow_per_hour = 600\n",
     f"[[stream.mix]]\n{QUARTER}share = 1.0\nspeed_kmh = {{dist = \"norm\", loc = 80, "
     f"sigma = 8}}\n", "stream.mix[0].speed_kmh.sigma: norm takes no parameter 'sigma'"),
    ("vehicles = 2\nflow_per_hour = 600\n",
     f"[[stream.mix]]\n{QUARTER}share = 1.0\nspeed_kmh = 80\ngross_weight = {{dist = "
     f"\"norm\", loc = 1, scale = 0.2}}\n",
     "stream.mix[0].gross_weight: norm(loc=1, scale=0.2) can go below the key's lower bound"),
    ("vehicles = 2\nflow_per_hour = 3000\nmin_gap = 1.5\n", MIX,
     "flow_per_hour = 3000 is a mean headway of 1.2 s, which min_gap = 1.5 s does not "
     "allow; allowed: flow_per_hour below 3600 / min_gap = 2400"),
    (f"vehicles = {STREAM_VEHICLES_LIMIT + 1}\nflow_per_hour = 600\n", MIX,
     f"stream.vehicles: vehicles = {STREAM_VEHICLES_LIMIT + 1}: at most "
     f"{STREAM_VEHICLES_LIMIT} vehicles in one scenario"),
    ("duration = 600.0\nflow_per_hour = 600\n", MIX,
     f"realisation 0: stream.duration, stream.flow_per_hour: the stream draws more than "
     f"{STREAM_VEHICLES_LIMIT} vehicles"),
    ("flow_per_hour = 600\n", MIX, "give vehicles (a count) or duration [s]"),
    ("vehicles = 3\nflow_per_hour = 600\n[solver]\ndt = 2e-7\n", MIX,
     "3 vehicles over 6.822 s of stream); allowed without --force: 20,000,000"),
    ("vehicles = 2\nflow_per_hour = 600\nheadway = \"constant\"\nmin_gap = 1.0\n", MIX,
     "min_gap applies to headway = \"exponential\""),
    ("vehicles = 2\nflow_per_hour = 600\n",
     f"[[stream.mix]]\n{QUARTER}share = 1.0\nspeed_kmh = 72.0\nspam = 1\n",
     "stream.mix[0].spam: unknown key; allowed here:"),
])
def test_bad_streams_are_exit_2_naming_the_key(tmp_path, stream, mix, expect):
    # (the steps of every realisation are checked, not only those of the first)
    p = write(tmp_path, _stream(stream, mix))
    r = invoke("validate", p)
    assert r.exit_code == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stdout + r.stderr
    assert expect in r.stderr, r.stderr
    assert str(p) in r.stderr


def test_realisations_of_a_stream_on_a_smooth_road_differ_and_no_warning_says_otherwise(
        tmp_path):
    text = _stream("vehicles = 2\nflow_per_hour = 900\n").replace('class = "A"',
                                                                  'class = "smooth"')
    r = invoke("validate", write(tmp_path, text))
    assert r.exit_code == 0 and "identical results" not in r.stderr, r.stderr
    s = _summary(_run(tmp_path, text, "smooth"))
    assert s["stream_span"].nunique() == 2 and s["max_midspan_moment"].nunique() == 2


def test_a_stream_beside_a_vehicle_is_exit_2(tmp_path):
    p = write(tmp_path, _stream("vehicles = 2\nflow_per_hour = 600\n")
              + "[vehicle]\nspeed_kmh = 60.0\n")
    r = invoke("validate", p)
    assert r.exit_code == 2 and "[stream] and [vehicle] exclude each other" in r.stderr


def test_shares_are_normalised_and_speeds_truncated_with_a_note(tmp_path):
    mix = (f"[[stream.mix]]\n{QUARTER}share = 2.0\nspeed_kmh = {{dist = \"norm\", loc = 20, "
           f"scale = 10}}\n[[stream.mix]]\nmodel = \"moving_force\"\nshare = 2.0\n"
           f"speed_kmh = 80\n")
    p = write(tmp_path, _stream("vehicles = 3\nflow_per_hour = 600\n", mix))
    r = invoke("validate", p)
    assert r.exit_code == 0, r.stderr
    assert "the shares sum to 4, not 1; each is divided by 4 (mix[0] 0.5, mix[1] 0.5)" \
        in r.stderr
    assert "stream.mix[0].speed_kmh: norm(loc=20, scale=10) can go below 0 km/h; drawn " \
           "truncated to speeds above 0 (97.72 % of its mass)" in r.stderr
    spec = spec_of(load_case(p).case.stream, "x")
    assert [m.share for m in spec.mix] == [0.5, 0.5]
    d = draw(spec, stream_rng(0, 0))
    assert (d.speed_kmh > 0).all()
