"""`vpbi report`: read a results folder, fit the trend laws, write tables, plots, report.md."""

from __future__ import annotations

import base64
import json
import math
import re
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from .. import __version__
from ..core.metrics import report_names
from ..fmt import brief, brief_list
from ..run import columns
from ..run.columns import is_metric
from ..run.results import read_results
from ..run.store import REPORT_LISTING, atomic_write_bytes
from ..study.schema import CaseError
from ..textio import read_utf8, write_utf8
from . import plots
from .fit import LAWS, aggregate, axis_step, display_formula, fit_all, relative_table

HISTORY_RESPONSES = ["midspan_displacement", "body_acceleration", "tire_force",
                     "pavement_deformation"]


def find_studies(path: Path) -> list[Path]:
    path = Path(path)
    if not path.exists():
        raise CaseError(f"{path}: results folder not found")
    if not path.is_dir():
        raise CaseError(f"{path}: not a folder (expected a results folder written by vpbi run)")
    if (path / "summary.parquet").exists():
        return [path]
    found = sorted(p.parent for p in path.glob("*/summary.parquet"))
    if not found:
        raise CaseError(f"{path}: no summary.parquet here or in its sub-folders; not a vpbi "
                        f"results folder (run `vpbi run CASE.toml` first, or finish an "
                        f"interrupted run with --resume)")
    return found


REALIZATIONS = "roughness.realizations"


def _parse_at(at: list[str], summary: pd.DataFrame, where: str, groups: list,
              plotted: list, axis: str | None) -> dict:
    """--at KEY=VALUE: KEY a swept axis (its summary column) that is not the only one
    plotted, VALUE one of its grid values. groups: every axis group ({name: column});
    plotted: the groups fitted along."""
    out = {}
    for item in at or []:
        if "=" not in item:
            raise CaseError(f"--at {item!r}: expected KEY=VALUE, e.g. --at speed_kmh=90")
        k, v = item.split("=", 1)
        k = k.strip()
        group = next((g for g in groups if k in g.values()), None)
        if group is None or [group] == plotted:
            others = [c for g in groups if g not in plotted for c in g.values()]
            raise CaseError(f"{where}: --at {k}: {_why_not_at(k, group, axis)}; allowed: "
                            f"{', '.join(others) or 'none (no other axis)'}")
        col = summary[k]
        values = sorted(col.dropna().unique(), key=lambda x: (isinstance(x, str), x))
        if not pd.api.types.is_numeric_dtype(col):
            out[k] = v.strip()
            found = out[k] in values
        else:
            try:
                out[k] = float(v)
            except ValueError:
                raise CaseError(f"--at {k}={v}: expected a number") from None
            found = np.isclose(np.asarray(values, dtype=float), out[k], rtol=1e-9,
                               atol=0).any()
        if not found:
            raise CaseError(f"{where}: --at {k}={brief(v)}: not a value of the grid; "
                            f"allowed: {brief_list(values)}")
    return out


def _why_not_at(key: str, group: dict | None, axis: str | None) -> str:
    if group is None:
        return "is not a swept axis"
    if axis is None:
        return "is the study's only axis (it is plotted along); there is no other to fix"
    if axis in group and group[axis] != key:
        return f"is swept together with --axis {axis} (combine = \"zip\")"
    return f"is the axis being plotted (--axis {axis})"


def _chosen(axis: str | None, groups: list, summary: pd.DataFrame, where: str) -> list:
    """The axes to fit along: the groups, or the one --axis names, its member first (the
    others of a zip group go with it as labels)."""
    if axis is None:
        return groups
    for g in groups:
        if axis in g:
            return [{axis: g[axis], **{n: c for n, c in g.items() if n != axis}}]
    col = "contact_length" if axis == "contact_patch" else axis
    if col not in summary.columns or is_metric(col):
        names = [n for g in groups for n in g]
        raise CaseError(f"--axis {axis}: not an axis of this study; axes: "
                        f"{', '.join(names) or 'none (a single scenario)'}")
    return [{axis: col}]


def _slice(summary, group: dict, fixed: dict, groups: list, given=()):
    """Rows along the group's columns with every other axis at the given (``given``: by
    --at) or baseline (first) value, and the slice in words."""
    df = summary
    said = []
    along = set(group.values())
    for col in (c for g in groups for c in g.values() if c not in along):
        if col in fixed:
            val, how = fixed[col], "given" if col in given else "the most roads"
        else:
            val, how = df[col].iloc[0], "first grid value"
        if isinstance(val, str) or not pd.api.types.is_numeric_dtype(df[col]):
            df = df[df[col] == val]
        else:
            df = df[np.isclose(df[col].astype(float), float(val), rtol=1e-9, atol=0)]
        said.append(f"{plots.value_text(col, val)} ({how})")
    return df, said


def _fmt(v, digits=4):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, (int, np.integer)):
        return str(v)
    if isinstance(v, (float, np.floating)):
        return f"{v:.{digits}g}"
    return str(v)


def _md_table(df: pd.DataFrame) -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, row in df.iterrows():
        lines.append("| " + " | ".join(_fmt(row[c]) for c in cols) + " |")
    return "\n".join(lines)


def make_report(results: Path, out: Path | None = None, axis: str | None = None,
                at: list[str] | None = None, metrics: list[str] | None = None,
                laws: list[str] | None = None, fmt: str = "md",
                histories: bool = True, force: bool = False) -> dict:
    results = Path(results)
    where = str(results)
    # the manifest checked, and the summary as the run recorded it, read once (store.py)
    res = read_results(results, histories, force)
    summary, warnings = res.summary, res.warnings
    if summary.empty:
        raise CaseError(f"{where}: summary.parquet has no rows; nothing to report")
    ok = summary[summary["status"] == "ok"]
    if ok.empty:
        raise CaseError(f"{where}: every scenario failed (see the status column); nothing to "
                        f"report")
    hist_path = res.histories_path
    if histories and res.made_without_histories:
        histories = False  # the run wrote none (output.histories = false): nothing to plot
    elif histories and not hist_path.exists():
        raise CaseError(f"{where}: no histories.parquet (removed, or the run did not "
                        f"finish); run the study again, or pass --no-histories to report "
                        f"without time-history plots")
    laws = check_laws(laws)
    metrics = metrics or [m for m in report_names() if m in ok and ok[m].notna().any()]
    for m in metrics:
        if m not in summary.columns:
            raise CaseError(f"--metrics: unknown metric {m!r}; allowed: "
                            f"{', '.join(c for c in summary.columns if is_metric(c))}")
    groups = res.axis_groups()
    design = res.grid.get("sample")
    if design and axis is None:
        # a sampled study: its distributions, and its Sobol indices for sobol-sa; the
        # sweep's axes (every grid point sampled) group the rows
        return _sample_report(res, summary, ok, metrics, design, out, fmt)
    chosen = _chosen(axis, groups, summary, where)
    if not chosen and axis is None and res.case.get("extremes"):
        # no axis to plot against: the scenarios' distributions and their extremes
        return _sample_report(res, summary, ok, metrics, None, out, fmt)
    if not chosen:
        if not res.has_manifest:  # the axes are read from it
            raise CaseError(f"{results / 'manifest.json'}: missing (removed after the run?); "
                            f"the report reads the study's swept axes from it: run the study "
                            f"again with --overwrite, or name the axis with --axis")
        raise CaseError(f"{where}: the study has no swept axis with two or more values; "
                        f"nothing to fit")
    if not any(g == chosen[0] or set(g) == set(chosen[0]) for g in groups):
        groups = groups + chosen  # --axis names a column the manifest does not sweep
    if REALIZATIONS in summary.columns and summary[REALIZATIONS].nunique() > 1:
        groups = groups + [{REALIZATIONS: REALIZATIONS}]
    fixed = _parse_at(at, summary, where, groups, chosen, axis)
    given = set(fixed)
    if any(REALIZATIONS in g for g in groups):  # swept road counts: at the most roads
        fixed.setdefault(REALIZATIONS, float(summary[REALIZATIONS].max()))
    # every slice checked before anything is written
    sections = [_section(summary, g, fixed, groups, given, where, metrics) for g in chosen]
    out = _report_folder(results, out)
    all_fits, best_rows, files = [], [], []
    for sec in sections:
        name, col, agg = sec["axis"], sec["column"], sec["agg"]
        sec["rel"].to_csv(out / f"relative_{slug(name)}.csv", index=False)
        agg.to_csv(out / f"table_{slug(name)}.csv", index=False)
        files += [f"relative_{slug(name)}.csv", f"table_{slug(name)}.csv"]
        numeric = pd.api.types.is_numeric_dtype(agg[col])
        step = axis_step(agg[col]) if numeric else float("nan")
        for m in metrics:
            png = f"{slug(name)}__{m}.png"
            if numeric:
                fits = fit_all(agg[col], agg[m], col, m, laws, step, res.unit(col))
                all_fits += fits
                sec["fits"] += fits
                files += plots.trend_plot(out / png, col, m, agg, fits, sec["note"])
                best_rows.append(_best_row(name, m, fits))
            else:
                files += plots.bar_plot(out / png, col, m, agg, sec["note"])
            sec["plots"].append(png)
        codes = _code_columns(sec["df"]) if numeric else []
        if codes:
            png = f"{slug(name)}__codes.png"
            files += plots.code_plot(out / png, col, aggregate(sec["df"], col, codes),
                                     sec["note"])
            sec["plots"].append(png)
        if histories:
            sec["history_plots"] = _history_plots(out, hist_path, sec)
            files += sec["history_plots"]
    if axis is None:
        files += _family_plots(summary, sections, groups, fixed, given, metrics, out)
    fits_df = pd.DataFrame([_flat(f) for f in all_fits])
    fits_df.to_csv(out / "fits.csv", index=False, encoding="utf-8")
    write_utf8(out / "fits.json", json.dumps([f.as_dict() for f in all_fits], indent=2,
                                             default=_json_default))
    files += ["fits.csv", "fits.json"]
    md = _markdown(res, sections, best_rows, laws)
    ext_files, ext_lines = _extremes(res, ok, metrics, out)
    files += ext_files
    md = md.rstrip("\n") + "\n" + "\n".join(ext_lines) + "\n" if ext_lines else md
    write_utf8(out / "report.md", md)
    files.append("report.md")
    if fmt == "html":
        write_utf8(out / "report.html", _html(md, out))
        files.append("report.html")
    _write_listing(out, files)
    return {"study": res.study, "out_dir": str(out), "files": files, "best": best_rows, "warnings": warnings}


def _extremes(res, ok, metrics: list, out: Path) -> tuple[list, list]:
    """extremes.csv where the case has [extremes] (report/extremes.py): per grid point
    and metric, the law fitted to its block maxima and the characteristic value; (files
    written, report.md lines)."""
    cfg = res.case.get("extremes")
    if not cfg:
        return [], []
    from .extremes import extremes_table

    wanted = cfg.get("metrics") or metrics
    unknown = [m for m in wanted if m not in ok.columns]
    if unknown:
        raise CaseError(f"{res.folder}: extremes.metrics: {', '.join(unknown)} not in the "
                        f"summary; allowed: {', '.join(c for c in ok.columns if is_metric(c))}")
    by = [c for c in res.grid.get("axes", {}) if c != REALIZATIONS and c in ok.columns]
    table = extremes_table(ok, wanted, by, cfg)
    table.to_csv(out / "extremes.csv", index=False, encoding="utf-8")
    shown = [c for c in table.columns if not c.endswith(("_lo", "_hi"))]
    return ["extremes.csv"], [
        "", "## Extremes", "",
        f"Maxima of blocks of {cfg['block']} consecutive scenarios fitted with "
        f"{cfg['distribution']} (maximum likelihood; 95 % intervals in extremes.csv, "
        f"parametric bootstrap); the characteristic value is exceeded once in "
        f"{cfg['return_period']:g} blocks on average.", "", _md_table(table[shown])]


def _report_folder(results: Path, out) -> Path:
    """The report's folder (--out, else results/report), checked and made."""
    out = Path(out) if out else results / "report"
    _check_report_folder(out, explicit=out != results / "report")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CaseError(f"{out}: cannot make the report folder: {exc.strerror or exc}") \
            from None
    return out


def _sample_report(res, summary, ok, metrics, design: dict | None, out, fmt: str) -> dict:
    """statistics.csv, a histogram and ECDF per metric, and for a sobol-sa design
    sensitivity.csv with a bar plot of the indices per metric; report.md saying so.
    design None: a study with no axis but [extremes] (its scenarios are road draws)."""
    from .sensitivity import sensitivity_table, statistics_table

    results = res.folder
    by = [c for c in res.grid.get("axes", {}) if c != REALIZATIONS and c in summary.columns]
    out = _report_folder(results, out)
    files = []
    stats = statistics_table(ok, metrics, by)
    stats.to_csv(out / "statistics.csv", index=False, encoding="utf-8")
    files.append("statistics.csv")
    figures = []
    for m in metrics:
        png = f"distribution__{m}.png"
        how = f"{design['method']} design" if design else "road realisations"
        files += plots.distribution_plot(out / png, m, ok[m].to_numpy(dtype=float),
                                         f"{len(ok)} scenarios ({how})")
        figures.append(png)
    sens = None
    if design and design.get("method") == "sobol-sa":
        names = list(design.get("inputs", {}))
        sens = sensitivity_table(summary, metrics, names, by)
        sens.to_csv(out / "sensitivity.csv", index=False, encoding="utf-8")
        files.append("sensitivity.csv")
        for m in metrics:
            part = sens[sens["metric"] == m]
            if part.empty or by:
                continue
            png = f"sensitivity__{m}.png"
            files += plots.sensitivity_plot(out / png, m, part,
                                            f"N = {design['n']}, 95 % intervals (bootstrap)")
            figures.append(png)
    if design:
        lines = [f"# {res.study}", "",
                 f"Sampled study: {design['method']}, {design['rows']} points per grid "
                 f"point (n = {design['n']}, seed {design['seed']}).", "",
                 "| input | distribution |", "|---|---|"]
        lines += [f"| {k} | {v} |" for k, v in design.get("inputs", {}).items()]
    else:
        lines = [f"# {res.study}", "", f"{len(ok)} scenarios of one grid point."]
    lines += ["", "## Statistics", "", _md_table(stats[[c for c in stats.columns if not
                                                      c.endswith(("_lo", "_hi"))]])]
    if sens is not None:
        lines += ["", "## Sobol indices", "", _md_table(sens)]
    lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in figures]
    ext_files, ext_lines = _extremes(res, ok, metrics, out)
    files += ext_files
    lines += ext_lines
    write_utf8(out / "report.md", "\n".join(lines) + "\n")
    files.append("report.md")
    if fmt == "html":
        write_utf8(out / "report.html", _html("\n".join(lines), out))
        files.append("report.html")
    _write_listing(out, files)
    return {"study": res.study, "out_dir": str(out), "files": files, "best": [],
            "warnings": res.warnings}


FAMILY_LINES = 8  # at most this many lines in one figure (values of the second axis)


def _family_plots(summary, sections, groups, fixed, given, metrics, out) -> list:
    """On a grid of two numeric axes (the second with at most FAMILY_LINES values), per
    metric the means along the first with one line per value of the second:
    '<first>_by_<second>__<metric>.png', listed with the first axis's plots."""
    swept = [g for g in groups if REALIZATIONS not in g]
    if len(swept) != 2 or len(sections) != 2 or any(len(g) != 1 for g in swept):
        return []
    (first,), (second,) = (tuple(g.values()) for g in swept)
    cols = [first, second]
    if not all(pd.api.types.is_numeric_dtype(summary[c]) for c in cols) \
            or summary[second].nunique() > FAMILY_LINES:
        return []
    df, said = _slice(summary, {first: first, second: second}, fixed, groups, given)
    df = df[df["status"] == "ok"]
    agg = df.groupby(cols, sort=True)[metrics].mean().reset_index()
    n_real = int(df.groupby(cols).size().max()) if len(df) else 0
    note = "; ".join(said + ([f"means of {n_real} road realisations"] if n_real > 1 else []))
    files = []
    for m in metrics:
        png = f"{slug(first)}_by_{slug(second)}__{m}.png"
        files += plots.family_plot(out / png, first, second, m, agg, note)
        sections[0]["plots"].append(png)
    return files


def _code_columns(df: pd.DataFrame) -> list:
    """The columns of the design-code figure (computed IM and the codes' values) where the
    slice has the IM and at least one code value; else none (no figure)."""
    codes = [name for name, _, _ in plots.CODE_LINES
             if name in df and df[name].notna().any()]
    if "im" not in df or not df["im"].notna().any() or not codes:
        return []
    return ["im"] + codes


def check_laws(laws: list[str] | None) -> list[str]:
    """--laws: the names given (all laws without it); exit 2 for one that is not a law."""
    for law in laws or []:
        if law not in LAWS:
            raise CaseError(f"--laws: unknown law {law!r}; allowed: {', '.join(LAWS)}")
    return laws or list(LAWS)


def _section(summary, group: dict, fixed: dict, groups: list, given: set, where: str,
             metrics: list) -> dict:
    """One axis of the report: its slice, the means per value (the other members of a
    zip group beside them as labels) and relative differences; exit 2 where the slice
    has fewer than two values."""
    (name, col), *together = group.items()
    df, said = _slice(summary, group, fixed, groups, given)
    df = df[df["status"] == "ok"]
    if df[col].nunique() < 2:
        raise CaseError(f"{where}: along {name} the slice ({'; '.join(said) or 'every point'})"
                        f" has fewer than two values")
    agg = aggregate(df, col, metrics)
    firsts = df.groupby(col, sort=False).first()
    for i, (_, other) in enumerate(together, start=1):
        agg.insert(i, other, firsts.loc[agg[col], other].to_numpy())
    n_real = int(agg["n"].max())
    with_it = ", ".join(_words(o) for o, _ in together)
    note = "; ".join(([f"swept with it: {with_it} (values in table_{slug(name)}.csv)"]
                      if with_it else []) + said
                     + ([f"mean ± s.d. of {n_real} road realisations"] if n_real > 1 else []))
    return {"axis": name, "column": col, "together": [c for _, c in together], "slice": said,
            "n_points": len(agg), "realizations": n_real, "plots": [], "fits": [],
            "agg": agg, "rel": relative_table(agg, col, metrics), "df": df, "note": note}


def _words(axis: str) -> str:
    """An axis in words: 'bridge static influence file'."""
    return (columns.find(axis) or columns.axis_column(axis)).label


def _best_row(axis: str, metric: str, fits: list) -> dict:
    """The best-laws table's row: the law in the figure's units, or why there is none."""
    ranked = sorted((f for f in fits if f.ok and f.rank), key=lambda f: f.rank)
    top = ranked[0] if ranked else None
    if top is None:
        law = "no law could be fitted"
    elif not top.best:
        law = top.no_trend
    else:
        law = _law_in_units(top)
    return {"axis": axis, "metric": metric, "best law": law,
            "R²": top.r2 if top else float("nan"),
            "trend": top.growth if top and top.best else "",
            "runner-up": ranked[1].law if len(ranked) > 1 and top.best else "–"}


def _law_in_units(fit) -> str:
    """'max deflection at mid-span [mm] = 0.02552·span^3.001  (span in m)'."""
    c, a = columns.find(fit.metric), columns.find(fit.axis) or columns.axis_column(fit.axis)
    scale = c.display_scale if c else 1.0
    unit = columns.pretty(c.shown_unit) if c else "-"
    return display_formula(fit, scale, fit.axis, columns.pretty(a.unit),
                           c.label if c else fit.metric, unit)


def _read_parquet(path: Path, read, **kwargs):
    """read(file, **kwargs) on the file opened by Python: pyarrow encodes a path it is
    given as UTF-8, which fails on (or, in a Latin-1 locale, misses) a folder whose name
    the locale decoded otherwise; Python's open finds any name."""
    with open(path, "rb") as fh:
        return read(fh, **kwargs)


def _check_report_folder(out: Path, explicit: bool) -> None:
    """A report goes into a new or empty folder, one it made before (its listing), or the
    default RESULTS/report; a --out folder holding other files is refused, so no file the
    user made is replaced."""
    if out.exists() and not out.is_dir():
        raise CaseError(f"{out}: exists and is not a folder; choose another --out")
    if not explicit and out.is_symlink():  # vpbi's own folder name, pointing elsewhere
        raise CaseError(f"{out}: is a symbolic link; vpbi writes a results folder's report "
                        f"only into a real report/ folder there (files behind the link are "
                        f"not vpbi's to replace): remove the link, or give --out")
    if explicit and out.is_dir() and any(out.iterdir()) and not (out / REPORT_LISTING).exists():
        raise CaseError(f"{out}: folder is not empty and holds no vpbi report; choose a new "
                        f"or empty folder for --out")


def _write_listing(out: Path, files: list) -> None:
    """The files this report wrote (and earlier ones listed), so --overwrite of the results
    removes exactly these."""
    listing = out / REPORT_LISTING
    old = []
    if listing.exists():
        try:
            old = json.loads(read_utf8(listing)).get("files", [])
        except (OSError, ValueError, AttributeError):
            old = []
    names = sorted(set(old) | set(files))
    atomic_write_bytes(listing, json.dumps({"tool": "vpbi report", "files": names},
                                           indent=1).encode())


def _json_default(o):
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)


def _flat(f) -> dict:
    d = {"axis": f.axis, "metric": f.metric, "law": f.law, "ok": f.ok, "message": f.message,
         "formula": f.formula, "r2": f.r2, "rmse": f.rmse, "aicc": f.aicc, "aic": f.aic,
         "n": f.n,
         "best": f.best, "rank": f.rank, "growth": f.growth, "no_trend": f.no_trend}
    for k, v in f.params.items():
        d[f"param_{k}"] = v
        d[f"stderr_{k}"] = f.stderr.get(k, float("nan"))
    return d


def slug(name: str) -> str:
    """A file-name-safe form of an axis name: 'traffic[*].speed_kmh' -> 'traffic_all.speed_kmh'."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name.replace("[*]", "_all"))


def _history_plots(out: Path, hist_path: Path, sec: dict) -> list[str]:
    """One figure per scenario at the smallest, middle and largest axis value (each value's
    first realisation): the HISTORY_RESPONSES, one panel each, every vehicle's and axle's
    column in it."""
    df, name, col = sec["df"], sec["axis"], sec["column"]
    vals = list(sec["agg"][col])
    pick = list(dict.fromkeys([vals[0], vals[len(vals) // 2], vals[-1]]))
    rows = {v: df[df[col] == v].sort_values(["realization", "case_id"]).iloc[0] for v in pick}
    try:
        names = _read_parquet(hist_path, pq.read_schema).names
        wanted = [c for c in names if columns.history_base(c) in HISTORY_RESPONSES]
        table = _read_parquet(hist_path, pq.read_table,
                              filters=[("case_id", "in", [int(r["case_id"])
                                                          for r in rows.values()])],
                              columns=["case_id", "t", "x"] + wanted).to_pandas()
    except (OSError, ValueError, KeyError, pa.ArrowException) as exc:
        raise CaseError(f"{hist_path}: not a readable histories table ({exc}); run the study "
                        f"again (--resume rebuilds it), or pass --no-histories") from None
    files = []
    for k, (v, row) in enumerate(rows.items()):
        h = table[table["case_id"] == row["case_id"]]
        panels = [(q, [(c, h[c].to_numpy()) for c in wanted
                       if columns.history_base(c) == q and h[c].notna().any()])
                  for q in HISTORY_RESPONSES]
        panels = [p for p in panels if p[1]]
        if not panels:
            continue
        scenario = [plots.value_text(c, row[c]) for c in [col] + sec["together"]]
        note = "; ".join(scenario + sec["slice"] + [f"road realisation {row['realization']}"])
        png = f"history_{slug(name)}__{_value_slug(v, k)}.png"
        files += plots.history_plot(out / png, h["t"], h["x"], float(row["span"]), panels,
                                    note)
    return files


def _value_slug(value, k: int) -> str:
    """An axis value in a file name: '50', 'modes_h5p4.csv'; 'point2' for a long one."""
    if isinstance(value, (int, float, np.integer, np.floating)):
        return f"{value:g}"
    text = slug(str(value))
    return text if len(text) <= 32 else f"point{k + 1}"


def _markdown(res, sections, best_rows, laws) -> str:
    results, manifest, summary, warnings = res.folder, res.manifest, res.summary, res.warnings
    case = res.case
    study = case.get("study", {})
    grid = res.grid
    lines = [f"# vpbi report — {res.study}", ""]
    if warnings:  # reported with --force: the results are not as the run recorded them
        lines += ["**Reported with --force: these results failed their checks**", ""]
        lines += [f"- {w}" for w in warnings] + [""]
    if study.get("description"):
        lines += [study["description"], ""]
    lines += [
        "| fact | value |", "|---|---|",
        f"| results | `{results}` |",
        f"| tool version (run / report) | {manifest.get('version', '?')} / {__version__} |",
        f"| case file | `{manifest.get('case_file', '?')}` |",
        f"| case SHA-256 | `{manifest.get('case_sha256', '?')}` |",
        f"| grid | {grid.get('points', '?')} points × "
        f"{grid.get('realizations_label', grid.get('realizations', 1))} "
        f"realisations = {grid.get('scenarios', len(summary))} scenarios "
        f"({grid.get('combine', '')}) |",
        f"| scenarios ok / failed | {(summary['status'] == 'ok').sum()} / "
        f"{(summary['status'] != 'ok').sum()} |",
        f"| run finished | {manifest.get('finished', '?')} |",
        f"| report made | {time.strftime('%Y-%m-%d %H:%M:%S')} |",
        f"| laws tried | {', '.join(laws)} (best = lowest AICc; within 2 units the law with fewer parameters) |", ""]
    if best_rows:
        lines += ["## Best laws", "", _md_table(pd.DataFrame(best_rows)), ""]
    for sec in sections:
        lines += [f"## Along {sec['axis']}", ""]
        if sec["slice"]:
            lines += ["Slice: " + "; ".join(sec["slice"]) + ".", ""]
        if sec["realizations"] > 1:
            lines += [f"Each point is the mean of {sec['realizations']} roughness realisations "
                      f"(standard deviation and 95th percentile in `table_{slug(sec['axis'])}.csv`); "
                      f"laws are fitted to the means.", ""]
        rel = sec["rel"]
        cols = [sec["column"]] + [c for c in rel.columns if c.endswith("_rel_pct")]
        lines += ["### Relative differences against the first value [%]", "",
                  _md_table(rel[cols].rename(columns=lambda c: c.replace("_rel_pct", ""))), ""]
        if sec["fits"]:
            ft = pd.DataFrame([{"metric": f.metric, "law": f.law,
                                "formula": f.formula if f.ok else f"not fitted: {f.message}",
                                "R²": f.r2, "RMSE": f.rmse, "AICc": f.aicc,
                                "best": "yes" if f.best else "", "trend": f.growth}
                               for f in sec["fits"]])
            lines += ["### All fits", "", _md_table(ft), ""]
        lines += ["### Plots", ""]
        for png in sec["plots"] + sec.get("history_plots", []):
            if png.endswith(".png"):
                lines += [f"![{png}]({png})", ""]
    return "\n".join(lines)


def _html(md: str, out: Path) -> str:
    """A self-contained HTML page from the report's markdown (tables, headings, images)."""
    body, in_table = [], False
    for line in md.splitlines():
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if all(re.fullmatch(r"-+", c) for c in cells):
                continue
            tag = "th" if not in_table else "td"
            if not in_table:
                body.append("<table>")
                in_table = True
            body.append("<tr>" + "".join(f"<{tag}>{_inline(c)}</{tag}>" for c in cells)
                        + "</tr>")
            continue
        if in_table:
            body.append("</table>")
            in_table = False
        m = re.fullmatch(r"!\[(.*)\]\((.*)\)", line)
        if m:
            data = base64.b64encode((out / m.group(2)).read_bytes()).decode()
            body.append(f'<p><img alt="{m.group(1)}" src="data:image/png;base64,{data}"></p>')
        elif line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{_inline(line.lstrip('#').strip())}</h{level}>")
        elif line.strip():
            body.append(f"<p>{_inline(line)}</p>")
    if in_table:
        body.append("</table>")
    style = ("body{font-family:sans-serif;max-width:60em;margin:2em auto;line-height:1.4}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;"
             "padding:.25em .5em;font-size:.9em}th{background:#eee}img{max-width:100%}")
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>vpbi report</title>"
            f"<style>{style}</style></head><body>{''.join(body)}</body></html>")


def _inline(text: str) -> str:
    text = text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return re.sub(r"`([^`]*)`", r"<code>\1</code>", text)


