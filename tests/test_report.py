"""vpbi report: trend-law fitting, model choice, tables, plots and messages."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.image import imread
from typer.testing import CliRunner

from vpbi_cli.cli import app
from vpbi_cli.report.fit import fit_all, fit_law, growth_text

ROOT = Path(__file__).resolve().parents[1]
runner = CliRunner()
LAWS = ["linear", "exponential", "power", "quadratic"]


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


TRUE = {
    # law: (x grid, params)
    "linear": (np.linspace(1, 20, 15), {"a": 3.0, "b": 0.8}),
    "exponential": (np.linspace(0, 20, 15), {"a": 1.2e-4, "b": 0.3}),  # y over 5 decades
    "power": (np.linspace(1, 40, 15), {"a": 2.8e-8, "b": 3.0}),
    "quadratic": (np.linspace(-10, 10, 15), {"a": 5.0, "b": 1.0, "c": 0.4}),
}


@pytest.mark.parametrize("law", LAWS)
def test_synthetic_law_recovered_and_chosen(law):
    x, p = TRUE[law]
    from vpbi_cli.report.fit import LAWS as REG

    y_true = REG[law].func(x, *p.values())
    rng = np.random.default_rng(42)
    y = y_true * (1 + 0.003 * rng.standard_normal(x.size))  # 0.3 % multiplicative noise
    fits = fit_all(x, y, "x", "y", LAWS, 1.0, "m")
    best = [f for f in fits if f.best][0]
    assert best.law == law, [(f.law, f.aicc) for f in fits]
    for k, v in p.items():
        assert abs(best.params[k] - v) <= max(4 * best.stderr[k], 0.02 * abs(v)), (k, best)
    assert best.r2 > 0.999


def test_exponential_not_fitted_by_log_transform_only():
    # additive noise that is large for the small values: a pure log-linear fit would be
    # dragged by them; the least-squares fit on y recovers b within its standard error
    x = np.linspace(0, 10, 21)
    rng = np.random.default_rng(1)
    y = 2.0 * np.exp(0.4 * x) + rng.normal(0, 0.5, x.size)
    f = fit_law("exponential", x, np.abs(y))
    assert f.ok and abs(f.params["b"] - 0.4) < 3 * f.stderr["b"] + 0.01


def test_unfittable_law_is_reported():
    f = fit_law("power", np.array([0.0, 1, 2, 3]), np.array([1.0, 2, 3, 4]), "x")
    assert not f.ok and "power law needs x > 0" in f.message
    f = fit_law("quadratic", np.array([1.0, 2, 3]), np.array([1.0, 2, 3]))
    assert not f.ok and "at least 4 points" in f.message


def test_growth_wording():
    f = fit_law("exponential", np.array([20.0, 25, 30, 35, 40]),
                0.1 * np.exp(0.0152 * np.array([20.0, 25, 30, 35, 40])), "span")
    # exp(0.0152·5) - 1 = 7.9 %: the seed's "+7.9 % per 5 m of span"
    assert growth_text(f, 5.0, "span", "m") == "+7.9 % per 5 m of span"
    g = fit_law("linear", np.array([1.0, 2, 3]), np.array([2.0, 4, 6]), "speed")
    assert growth_text(g, 1.0, "speed", "m/s").startswith("slope 2 per 1 m/s")


@pytest.fixture(scope="module")
def span_results(tmp_path_factory):
    out = tmp_path_factory.mktemp("res") / "span_sweep"
    r = invoke("run", ROOT / "cases" / "span_sweep.toml", "--out", out, "-q")
    assert r.exit_code == 0, r.stderr
    return out


def test_span_sweep_report(span_results, tmp_path):
    rep = tmp_path / "rep"
    r = invoke("report", span_results, "--out", rep, "--format", "html", "--json")
    assert r.exit_code == 0, r.stderr
    info = json.loads(r.stdout)
    fits = pd.read_csv(rep / "fits.csv")
    disp = fits[(fits.metric == "max_midspan_displacement") & fits.best]
    assert disp.law.iloc[0] in ("exponential", "power")
    assert disp.r2.iloc[0] > 0.98
    j = json.loads((rep / "fits.json").read_text())
    assert {"params", "stderr", "r2", "rmse", "aicc", "formula", "best"} <= set(j[0])
    rel = pd.read_csv(rep / "relative_span.csv")
    assert rel["max_midspan_displacement_rel_pct"].iloc[0] == 0.0
    table = pd.read_csv(rep / "table_span.csv")
    assert {"max_tire_force_std", "max_tire_force_p95"} <= set(table.columns)
    assert (table["n"] == 10).all()  # 10 realisations per span, means are fitted
    md = (rep / "report.md").read_text()
    assert "case SHA-256" in md and "Best laws" in md and "mean of 10 roughness" in md
    html = (rep / "report.html").read_text()
    assert html.count("data:image/png;base64") == len([f for f in info["files"]
                                                       if f.endswith(".png")])
    pngs = sorted(rep.glob("*.png"))
    # 7 trend plots, the design-code figure, a history figure at 20, 30 and 40 m
    assert len(pngs) == 7 + 1 + 3 and (rep / "span__codes.png").exists()
    listed = set(json.loads((rep / ".vpbi-report.json").read_text())["files"])
    for p in pngs:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert p.with_suffix(".pdf").read_bytes()[:5] == b"%PDF-"  # the vector copy
        assert {p.name, p.with_suffix(".pdf").name} <= listed
        img = imread(p)
        assert img.shape[1] >= 3.5 * 300  # a journal column at 300 dpi
    # DAF does not change with span beyond the noise: no law is best, none drawn
    daf = fits[fits.metric == "daf"]
    assert not daf.best.any() and daf.no_trend.iloc[0].startswith("no trend")
    assert "no trend" in md


def test_results_reader_gives_the_units_the_folder_was_written_with(span_results):
    """run/results.read_results: the manifest, the summary, and each column's unit from its
    Parquet field metadata (not re-derived from today's contract), the swept axes."""
    import pyarrow.parquet as pq

    from vpbi_cli.run.results import read_results

    res = read_results(span_results)
    fields = pq.read_schema(span_results / "summary.parquet")
    for name in ("span", "dt", "speed", "max_midspan_displacement", "daf"):
        assert res.unit(name) == fields.field(name).metadata[b"unit"].decode()
    assert (res.unit("span"), res.unit("dt"), res.unit("max_tire_force")) == ("m", "s", "N")
    assert res.axes() == {"span": "span"} and res.study == "span_sweep"
    assert len(res.summary) == 50 and res.warnings == [] and not res.made_without_histories


def test_terminal_table(span_results, tmp_path):
    r = invoke("report", span_results, "--out", tmp_path / "r")
    assert r.exit_code == 0
    assert "max_midspan_displacement" in r.stdout and "R²" in r.stdout


def test_multi_axis_slice_and_at(tmp_path):
    case = tmp_path / "grid.toml"
    case.write_text('[study]\nname = "grid"\n[vehicle]\nspeed_kmh = 60.0\n'
                    '[bridge]\nmodes = 4\n[solver]\ndt = 0.001\n'
                    '[sweep]\nspan = [15.0, 20.0, 25.0, 30.0]\nspeed_kmh = [40.0, 80.0]\n')
    out = tmp_path / "res"
    assert invoke("run", case, "--out", out, "-q").exit_code == 0
    r = invoke("report", out, "--axis", "span", "--at", "speed_kmh=80", "--json")
    assert r.exit_code == 0, r.stderr
    md = (out / "report" / "report.md").read_text()
    assert "speed = 80 km/h (given)" in md
    r = invoke("report", out, "--no-histories")
    assert r.exit_code == 0
    md = (out / "report" / "report.md").read_text()
    assert "(first grid value)" in md and "Along speed_kmh" in md
    r = invoke("report", out, "--axis", "colour")
    assert r.exit_code == 2 and "not an axis" in r.stderr


def test_a_two_axis_grid_gets_one_line_per_value_of_the_second(tmp_path, monkeypatch):
    """span × speed_kmh: per metric 'span_by_speed_kmh__<metric>.png', whose lines are the
    means of the summary's rows at each (span, speed) (captured from the figure's data);
    listed under "Along span". A one-axis study, or --axis, draws none."""
    from vpbi_cli.report import plots

    case = tmp_path / "grid.toml"
    case.write_text('[study]\nname = "grid"\n[vehicle]\nspeed_kmh = 60.0\n'
                    '[bridge]\nmodes = 4\n[roughness]\nclass = "B"\nrealizations = 2\n'
                    '[solver]\ndt = 0.002\n[output]\nhistories = false\n'
                    '[sweep]\nspan = [15.0, 20.0, 25.0]\nspeed_kmh = [40.0, 80.0]\n')
    out = tmp_path / "res"
    assert invoke("run", case, "--out", out, "-q").exit_code == 0
    drawn, real = [], plots.family_plot

    def capture(path, axis, by, metric, agg, note=""):
        drawn.append((Path(path).name, axis, by, metric, agg.copy()))
        return real(path, axis, by, metric, agg, note)

    monkeypatch.setattr(plots, "family_plot", capture)
    assert invoke("report", out).exit_code == 0
    assert {d[0] for d in drawn} >= {"span_by_speed_kmh__daf.png",
                                     "span_by_speed_kmh__max_midspan_displacement.png"}
    summary = pd.read_parquet(out / "summary.parquet")
    means = summary.groupby(["span", "speed_kmh"])["daf"].mean()
    (_, _, _, _, agg), = [d for d in drawn if d[3] == "daf"]
    for _, row in agg.iterrows():
        assert row["daf"] == means[(row["span"], row["speed_kmh"])]
    assert len(agg) == 6
    md = (out / "report" / "report.md").read_text()
    assert md.index("span_by_speed_kmh__daf.png") > md.index("## Along span")
    assert (out / "report" / "span_by_speed_kmh__daf.pdf").exists()
    drawn.clear()
    assert invoke("report", out, "--axis", "span").exit_code == 0
    assert drawn == []


def test_report_messages_exit_2(tmp_path):
    r = invoke("report", tmp_path / "missing")
    assert r.exit_code == 2 and "not found" in r.stderr
    (tmp_path / "empty").mkdir()
    r = invoke("report", tmp_path / "empty")
    assert r.exit_code == 2 and "no summary.parquet" in r.stderr
    case = tmp_path / "nohist.toml"
    case.write_text('[vehicle]\nspeed_kmh = 60.0\n[bridge]\nmodes = 4\n[solver]\ndt = 0.001\n'
                    '[output]\nhistories = false\n[sweep]\nspan = [15.0, 20.0, 25.0]\n')
    out = tmp_path / "nh"
    assert invoke("run", case, "--out", out, "-q").exit_code == 0
    # made with output.histories = false (the manifest says so): no history figures, no error
    assert invoke("report", out).exit_code == 0
    assert invoke("report", out, "--no-histories").exit_code == 0
    # a run that wrote histories whose file has gone: exit 2 unless --no-histories
    case.write_text(case.read_text().replace("histories = false", "histories = true"))
    out2 = tmp_path / "gone"
    assert invoke("run", case, "--out", out2, "-q").exit_code == 0
    (out2 / "histories.parquet").unlink()
    r = invoke("report", out2)
    assert r.exit_code == 2 and "no histories.parquet" in r.stderr and "--no-histories" in r.stderr
    r = invoke("report", out, "--laws", "cubic", "--no-histories")
    assert r.exit_code == 2 and "unknown law" in r.stderr
    assert "Traceback" not in r.stdout + r.stderr


def test_three_points_fall_back_to_aic():
    x = np.array([50.0, 60.0, 80.0])
    fits = fit_all(x, 2.0 + 0.01 * x, "speed_kmh", "y", LAWS, 10.0, "km/h")
    best = [f for f in fits if f.best]
    assert len(best) == 1 and best[0].law == "linear" and np.isnan(best[0].aicc)


# ------------------------------------------------------------ every study, every figure
TINY = '[study]\nname = "{name}"\n{vehicle}\n[bridge]\nmodes = 3\n[solver]\ndt = 0.002\n' \
       '[roughness]\nrealizations = {roads}\n[sweep]\n{sweep}\n'
ONE_VEHICLE = "[vehicle]\npreset = \"hs20\"\nspeed_kmh = 60.0"
TWO_TRUCKS = ('[[traffic]]\npreset = "quarter_truck"\nspeed_kmh = 60.0\n'
              '[[traffic]]\npreset = "quarter_truck"\nspeed_kmh = 40.0')
STUDIES = {  # a 1-axis, a 3-axis, a zip-swept and a traffic study, a few points each
    "one_axis": (ONE_VEHICLE, 2, "span = [10.0, 15.0, 20.0]"),
    "three_axes": (ONE_VEHICLE, 1, "span = [10.0, 15.0]\nspeed_kmh = [40.0, 80.0]\n"
                                   "Kp = [1.0e9, 1.0e10]"),
    "zipped": (ONE_VEHICLE, 1, 'combine = "zip"\nspan = [10.0, 15.0, 20.0]\n'
                               'speed_kmh = [40.0, 60.0, 80.0]'),
    "traffic": (TWO_TRUCKS, 1, '"traffic[1].speed_kmh" = [40.0, 80.0]\n'
                               '"traffic[1].direction" = ["+x", "-x"]'),
}


@pytest.fixture(scope="module")
def studies(tmp_path_factory):
    root = tmp_path_factory.mktemp("studies")
    for name, (vehicle, roads, sweep) in STUDIES.items():
        case = root / f"{name}.toml"
        case.write_text(TINY.format(name=name, vehicle=vehicle, roads=roads, sweep=sweep))
        r = invoke("run", case, "--out", root / "results" / name, "-q")
        assert r.exit_code == 0, r.stderr
    return root / "results"


def _layout_problems(fig) -> list:
    """Text outside the canvas, and legends over plotted points, lines or bars (display
    coordinates, after a draw)."""
    from matplotlib.collections import LineCollection
    from matplotlib.text import Text

    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    canvas = fig.bbox
    problems = []
    texts = [t for t in fig.texts + [fig._supxlabel, fig._suptitle] if t is not None]
    boxes = [(repr(t.get_text()), t.get_window_extent(renderer)) for t in texts
             if t.get_visible() and t.get_text().strip()]
    boxes += [("a legend", leg.get_window_extent(renderer)) for leg in fig.legends]
    for ax in fig.axes:  # tick labels as drawn, axis labels, titles, legends, texts
        boxes += [(f"axis {a.axis_name} of {ax.get_title()!r}", a.get_tightbbox(renderer))
                  for a in (ax.xaxis, ax.yaxis) if a.get_tightbbox(renderer) is not None]
        boxes.append((f"the axes {ax.get_title()!r}", ax.get_tightbbox(renderer)))
    for what, box in boxes:
        if (box.x0 < canvas.x0 - 1 or box.y0 < canvas.y0 - 1 or box.x1 > canvas.x1 + 1
                or box.y1 > canvas.y1 + 1):
            problems.append(f"{what} leaves the canvas: {box}")
    legends = [(ax, leg) for ax in fig.axes for leg in [ax.get_legend()] + fig.legends
               if leg is not None]
    for ax, legend in legends:
        box = legend.get_window_extent(renderer)
        points = [line.get_transform().transform(line.get_xydata()) for line in ax.lines
                  if len(line.get_xydata())]
        points += [np.concatenate([ax.transData.transform(s) for s in c.get_segments()])
                   for c in ax.collections if isinstance(c, LineCollection)
                   and c.get_segments()]
        for xy in points:
            inside = ((xy[:, 0] > box.x0) & (xy[:, 0] < box.x1) & (xy[:, 1] > box.y0)
                      & (xy[:, 1] < box.y1))
            if inside.any():
                problems.append(f"the legend of {ax.get_title()!r} covers data")
        for bar in ax.patches:
            if bar.get_window_extent(renderer).overlaps(box):
                problems.append("the legend covers a bar")
    return problems


def test_every_plot_of_every_study_keeps_its_text_on_the_canvas_and_its_data_clear(
        studies, tmp_path, monkeypatch):
    from vpbi_cli.report import plots

    checked, real_save = [], plots._save

    def save_checked(fig, path):
        checked.append((Path(path).name, _layout_problems(fig)))
        return real_save(fig, path)

    monkeypatch.setattr(plots, "_save", save_checked)
    r = invoke("report", studies, "--json")
    assert r.exit_code == 0, r.stderr
    kinds = {name.split("__")[0].split("_")[0] for name, _ in checked}
    assert "history" in kinds and len(checked) > 40
    assert [(n, p) for n, p in checked if p] == []
    # a history figure per scenario, the axles and vehicles named, time from deck entry
    names = {n for n, _ in checked}
    assert "history_span__10.png" in names and "history_traffic_1_.speed_kmh__80.png" in names
    # the computed IM against the design codes, along every numeric axis
    assert "span__codes.png" in names and "traffic_1_.speed_kmh__codes.png" in names


def test_a_zip_sweep_is_one_axis(studies):
    out = studies / "zipped"
    r = invoke("report", out, "--no-histories")
    assert r.exit_code == 0, r.stderr
    table = pd.read_csv(out / "report" / "table_span.csv")
    assert list(table.columns[:2]) == ["span", "speed_kmh"]  # the member beside it
    assert list(table.speed_kmh) == [40.0, 60.0, 80.0]
    assert not (out / "report" / "table_speed_kmh.csv").exists()
    r = invoke("report", out, "--no-histories", "--axis", "speed_kmh", "--out",
               studies.parent / "zip_speed")
    assert r.exit_code == 0, r.stderr
    assert (studies.parent / "zip_speed" / "speed_kmh__daf.png").exists()
    r = invoke("report", out, "--axis", "span", "--at", "speed_kmh=60")
    assert r.exit_code == 2 and "swept together with --axis span" in r.stderr


def test_at_works_without_axis_and_messages_stay_short(studies, tmp_path):
    out = studies / "three_axes"
    rep = tmp_path / "rep"
    r = invoke("report", out, "--no-histories", "--at", "Kp=1e10", "--out", rep)
    assert r.exit_code == 0, r.stderr
    md = (rep / "report.md").read_text()
    assert "Along span" in md and "Along Kp" in md and "(given)" in md
    r = invoke("report", out, "--no-histories", "--at", "Kp=3e9", "--out", tmp_path / "x")
    assert r.exit_code == 2 and "not a value of the grid" in r.stderr
    assert not (tmp_path / "x").exists()  # nothing written
    from vpbi_cli.fmt import brief, brief_list

    assert brief("[" + ", ".join(str(i) for i in range(100)) + "]") == \
        "[0, 1, 2, … (100 values)]"
    assert brief_list(list(range(50))) == "0, 1, 2, 3, 4, 5, … (50 values)"


def test_a_folder_of_studies_reports_every_one_it_can(studies, tmp_path):
    bad = studies / "zz_all_failed"
    bad.mkdir()
    (bad / "summary.parquet").write_bytes(b"not parquet")
    r = invoke("report", studies, "--no-histories", "--metrics", "daf")
    assert r.exit_code == 1, r.stderr
    assert f"not reported: {bad}" in r.stderr and "1 of 5 studies" in r.stderr
    for name in STUDIES:
        assert (studies / name / "report" / "report.md").exists()
    r = invoke("report", studies, "--no-histories", "--metrics", "daf", "--json")
    got = json.loads(r.stdout)
    assert r.exit_code == 1 and [g["results"] for g in got if "error" in g] == [str(bad)]
    import shutil

    shutil.rmtree(bad)
