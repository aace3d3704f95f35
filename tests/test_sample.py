"""Sampling designs (issue 35 item 1): [sample] in study/sample.py, the {dist = ...} syntax
in study/distributions.py. The marginals against their distributions (Kolmogorov-Smirnov),
Latin hypercube strata, the same rows at every batch size and executor, and the refusals
(a name scipy does not have, a parameter it does not take, a support below a key's lower
bound) or a truncation asked for."""

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from conftest import invoke, write
from vpbi_cli.study.grid import build_grid
from vpbi_cli.study.schema import CaseError, load_case

CASE = """
[study]
name = "smp"
[vehicle]
model = "quarter_car"
[pavement]
model = "spring_damper"
stiffness = 1.27e10
damping = 5.0e7
[bridge]
span = 20.0
modes = 3
[roughness]
class = "{cls}"
[solver]
dt = 0.002
[output]
histories = false
{sweep}
[sample]
n = {n}
method = "{method}"
seed = 5
[sample.vars]
speed_kmh = {{dist = "uniform", loc = 40, scale = 80}}
{more}
"""


def _grid(tmp_path, n=64, method="lhs", more="", sweep="", cls="smooth"):
    p = write(tmp_path, CASE.format(n=n, method=method, more=more, sweep=sweep, cls=cls))
    loaded = load_case(p)
    return build_grid(loaded.case, str(p)), p


def _column(grid, name):
    return np.array([v[0] for v in grid.axis(name).values], dtype=float)


@pytest.mark.parametrize("method", ["random", "lhs", "sobol", "halton"])
def test_marginals_match_their_distributions(tmp_path, method):
    more = ('Kp = {dist = "lognorm", s = 0.5, scale = 1e10}\n'
            '"vehicle.body_mass" = {dist = "norm", loc = 4500, scale = 2500, truncate = true}')
    grid, _ = _grid(tmp_path, n=1024, method=method, more=more)
    assert grid.size == 1024 and grid.sample == 3
    speed = _column(grid, "speed_kmh")
    assert stats.kstest(speed, stats.uniform(40, 80).cdf).pvalue > 0.01
    kp = _column(grid, "Kp")
    assert stats.kstest(kp, stats.lognorm(0.5, scale=1e10).cdf).pvalue > 0.01
    mass = _column(grid, "vehicle.body_mass")
    assert mass.min() > 0  # truncated at the key's lower bound (body_mass > 0)
    a = (0 - 4500) / 2500
    assert stats.kstest(mass, stats.truncnorm(a, np.inf, 4500, 2500).cdf).pvalue > 0.01


def test_latin_hypercube_fills_every_stratum(tmp_path):
    grid, _ = _grid(tmp_path, n=200, method="lhs",
                    more='Kp = {dist = "lognorm", s = 0.5, scale = 1e10}')
    for name, dist in (("speed_kmh", stats.uniform(40, 80)),
                       ("Kp", stats.lognorm(0.5, scale=1e10))):
        strata = np.floor(dist.cdf(_column(grid, name)) * 200).astype(int)
        assert sorted(strata.tolist()) == list(range(200)), name


def test_sobol_rounds_n_up_to_a_power_of_two_and_validate_says_so(tmp_path):
    grid, p = _grid(tmp_path, n=100, method="sobol")
    assert grid.size == 128 and grid.design.n == 128 and grid.design.n_given == 100
    out = invoke("validate", p, "-q")
    assert out.exit_code == 0, out.output
    assert "n = 100 is not a power of two: n = 128 is used" in out.output
    assert "128 scenarios" in out.output
    grid, _ = _grid(tmp_path, n=5, method="sobol-sa",
                    more='Kp = {dist = "lognorm", s = 0.5, scale = 1e10}')
    assert grid.design.n == 8 and grid.size == 8 * (2 + 2)


def test_with_a_sweep_every_grid_point_is_sampled_with_the_same_rows(tmp_path):
    grid, _ = _grid(tmp_path, n=16, sweep="[sweep]\nspan = [15.0, 20.0, 30.0]")
    assert grid.size == 48
    pts = [grid.point(i) for i in range(grid.size)]
    spans = [s["bridge.span"] for _, s in pts]
    assert spans == [15.0] * 16 + [20.0] * 16 + [30.0] * 16  # the sample varies fastest
    speeds = [s["vehicle.speed_kmh"] for _, s in pts]
    assert speeds[:16] == speeds[16:32] == speeds[32:]
    assert len(set(speeds[:16])) == 16


def test_the_same_seed_gives_the_same_samples_on_every_executor_and_batch_size(tmp_path):
    more = 'Kp = {dist = "lognorm", s = 0.5, scale = 1e10}'
    p = write(tmp_path, CASE.format(n=12, method="lhs", more=more, sweep="", cls="B"))
    tables = []
    for i, args in enumerate((["--batch-size", "12"], ["--batch-size", "5"],
                              ["--batch-size", "3", "--workers", "2"])):
        out = invoke("run", p, "--out", tmp_path / f"r{i}", "-q", *args)
        assert out.exit_code == 0, out.output
        tables.append(pd.read_parquet(tmp_path / f"r{i}" / "summary.parquet"))
    cols = ["case_id", "realization", "speed_kmh", "Kp", "daf", "max_tire_force"]
    for t in tables[1:]:
        pd.testing.assert_frame_equal(tables[0][cols], t[cols])
    # on a random road each point runs its own road (one more input of the design)
    assert tables[0]["realization"].nunique() == 12
    grid, _ = _grid(tmp_path, n=12, more=more, cls="B")
    again, _ = _grid(tmp_path, n=12, more=more, cls="B")
    assert grid.axes == again.axes


@pytest.mark.parametrize("spec, words", [
    ('{dist = "normx", loc = 1}', "sample.vars.Kp.dist: 'normx' is not a distribution of "
                                  "scipy.stats; allowed:"),
    ('{dist = "norm", mu = 1e10}', "sample.vars.Kp.mu: norm takes no parameter 'mu'; "
                                   "allowed: loc, scale"),
    ('{dist = "lognorm", scale = 1e10}', "sample.vars.Kp: lognorm needs its shape parameter s"),
    ('{dist = "norm", loc = 1e10, scale = 5e9}',
     "sample.vars.Kp: norm(loc=1e+10, scale=5e+09) can go below the key's lower bound "
     "(pavement.stiffness > 0"),
])
def test_a_bad_distribution_is_refused_with_its_key_path_and_nothing_written(
        tmp_path, spec, words):
    p = write(tmp_path, CASE.format(n=8, method="lhs", more=f"Kp = {spec}", sweep="",
                                    cls="smooth"))
    with pytest.raises(CaseError) as err:
        build_grid(load_case(p).case, str(p))
    assert str(p) in str(err.value) and words in str(err.value), str(err.value)
    out = invoke("run", p, "--out", tmp_path / "out", "-q")
    assert out.exit_code == 2 and words in out.output
    assert not (tmp_path / "out").exists()


def test_a_truncation_asked_for_draws_inside_the_key_and_says_so(tmp_path):
    more = 'Kp = {dist = "norm", loc = 1e10, scale = 5e9, truncate = true}'
    grid, p = _grid(tmp_path, n=512, more=more)
    kp = _column(grid, "Kp")
    assert kp.min() > 0
    dist = stats.truncnorm(-2.0, np.inf, 1e10, 5e9)
    assert stats.kstest(kp, dist.cdf).pvalue > 0.01
    out = invoke("validate", p, "-q")
    assert out.exit_code == 0, out.output
    assert "Kp: norm(loc=1e+10, scale=5e+09) truncated to [0, inf] (97.72 % of its mass)" \
        in out.output


def test_ishigami_through_the_reporting_code_gives_its_known_indices():
    from vpbi_cli.report.sensitivity import sensitivity_table
    from vpbi_cli.study.sample import unit_design

    u = unit_design("sobol-sa", 4096, 3, 1)
    x = -np.pi + 2 * np.pi * u
    y = np.sin(x[:, 0]) + 7 * np.sin(x[:, 1]) ** 2 + 0.1 * x[:, 2] ** 4 * np.sin(x[:, 0])
    df = pd.DataFrame({"case_id": np.arange(y.size), "f": y})
    t = sensitivity_table(df, ["f"], ["x1", "x2", "x3"], [])
    for col, ref in (("S1", (0.3139, 0.4424, 0.0)), ("ST", (0.5576, 0.4424, 0.2437))):
        got, conf = t[col].to_numpy(), t[f"{col}_conf"].to_numpy()
        assert np.all(np.abs(got - np.array(ref)) <= conf), (col, got, conf)


def test_speed_matters_more_than_a_stiffness_that_cannot_for_the_daf(tmp_path):
    from vpbi_cli.report.make import make_report

    text = CASE.format(n=32, method="sobol-sa", sweep="", cls="smooth",
                       more='Kp = {dist = "uniform", loc = 1e12, scale = 1e12}')
    text = text.replace('loc = 40, scale = 80', 'loc = 30, scale = 120')
    p = write(tmp_path, text)
    out = invoke("run", p, "--out", tmp_path / "r", "-q")
    assert out.exit_code == 0, out.output
    make_report(tmp_path / "r", histories=False)
    sens = pd.read_csv(tmp_path / "r" / "report" / "sensitivity.csv")
    daf = sens[sens["metric"] == "daf"].set_index("input")
    assert daf.loc["speed_kmh", "ST"] > 0.5 > 0.01 > daf.loc["Kp", "ST"]
    assert (tmp_path / "r" / "report" / "sensitivity__daf.png").exists()
    stats_ = pd.read_csv(tmp_path / "r" / "report" / "statistics.csv")
    assert {"mean", "mean_lo", "mean_hi", "q05", "q99_hi"} <= set(stats_.columns)


def test_statistics_intervals_hold_the_true_values_of_a_known_distribution():
    from vpbi_cli.report.sensitivity import statistics_row

    x = stats.gumbel_r(loc=2.0, scale=0.5).rvs(size=4000, random_state=3)
    row = statistics_row(x)
    ref = stats.gumbel_r(loc=2.0, scale=0.5)
    assert row["mean_lo"] <= ref.mean() <= row["mean_hi"]
    assert row["std_lo"] <= ref.std() <= row["std_hi"]
    for q in (5, 50, 95):
        assert row[f"q{q:02d}_lo"] <= ref.ppf(q / 100) <= row[f"q{q:02d}_hi"], q


def test_a_sample_plans_the_records_and_warnings_of_the_sweep_of_its_values(tmp_path):
    """A design's points are planned as a [sweep] zip of the same values is (issue 35: one
    path, in columns): the same records, step counts and warnings, and the counts of the
    points that earn them (K_p below the plausible 1e8 N/m³, speeds above 200 km/h)."""
    from vpbi_cli.run.plan import make_plan
    from vpbi_cli.study.points import _COLUMNS

    more = ('span = {dist = "uniform", loc = 15, scale = 30}\n'
            'Kp = {dist = "uniform", loc = 1e7, scale = 1e9}')
    text = CASE.format(n=40, method="random", more=more, sweep="", cls="smooth").replace(
        "loc = 40, scale = 80", "loc = 40, scale = 200")
    sampled = make_plan(load_case(write(tmp_path, text, "sampled.toml")))
    grid = sampled.grid
    lists = {name: [v[0] for v in grid.axis(name).values] for name in ("speed_kmh", "span",
                                                                         "Kp")}
    zip_text = text[:text.index("[sample]")] + "[sweep]\ncombine = \"zip\"\n" + "".join(
        f"{k} = [{', '.join(repr(x) for x in v)}]\n" for k, v in lists.items())
    swept = make_plan(load_case(write(tmp_path, zip_text, "swept.toml")))
    a, b = sampled.points, swept.points
    for name in _COLUMNS[1:]:  # (the vehicle numbers are the study's own)
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert sampled.total_steps == swept.total_steps
    words = [w.replace("sampled.toml: point", "swept.toml: sweep point")
             for w in sampled.warnings]
    assert words == swept.warnings
    assert any("pavement.stiffness" in w for w in words)  # the draws below 1e8 N/m³
    assert any("200" in w and "speed" in w for w in words)
