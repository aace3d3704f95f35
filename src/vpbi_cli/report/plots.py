"""Matplotlib figures from DataFrames (the only module that imports matplotlib).

One style for every figure (STYLE, sizes for a journal column or page): each is saved as
a 300 dpi PNG and a vector PDF beside it; legends sit outside the axes, so they hide no
data; long notes are wrapped to the figure's width."""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..fmt import brief  # noqa: E402
from ..run import columns  # noqa: E402
from .fit import LAWS, fit_quality, shown_params  # noqa: E402

COLUMN_WIDTH = 3.5  # in: one journal column (89 mm)
PAGE_WIDTH = 7.2  # in: the full page width of a two-column journal (183 mm)
DPI = 300
NOTE_SIZE = 6.5  # pt

STYLE = {
    "font.family": "DejaVu Sans", "font.size": 8, "axes.titlesize": 8,
    "axes.labelsize": 8, "xtick.labelsize": 7, "ytick.labelsize": 7, "legend.fontsize": 7,
    "lines.linewidth": 1.0, "lines.markersize": 4, "axes.linewidth": 0.6,
    "axes.grid": True, "axes.formatter.useoffset": False, "grid.alpha": 0.3, "grid.linewidth": 0.5,
    "legend.frameon": False, "legend.borderaxespad": 0.3,
    "figure.constrained_layout.use": True, "savefig.dpi": DPI,
    "pdf.fonttype": 42, "svg.fonttype": "none",  # text stays text in the vector copy
    # colour-blind-safe (Okabe-Ito)
    "axes.prop_cycle": matplotlib.cycler(color=["#0072B2", "#D55E00", "#009E73", "#CC79A7",
                                                "#E69F00", "#56B4E9", "#000000"]),
}


def value_text(axis: str, value) -> str:
    """'speed = 40 km/h', 'vehicle 2 direction = +x': an axis value in words and units
    (a long value, a list of 100 frequencies, by its first entries)."""
    c = columns.find(axis) or columns.axis_column(axis)
    unit = columns.pretty(c.unit)
    return f"{c.label} = {brief(value)}" + (f" {unit}" if unit != "-" else "")


def _figure(width: float, height: float, rows: int = 1):
    fig, axes = plt.subplots(rows, 1, figsize=(width, height), sharex=True, squeeze=False)
    return fig, list(axes[:, 0])


def _note(fig, note: str) -> None:
    """The slice and realisations under the axes, wrapped to the figure's width (a
    supxlabel: the layout makes room for it)."""
    if note:
        chars = int(fig.get_figwidth() * 72 / (NOTE_SIZE * 0.55))
        fig.supxlabel("\n".join(textwrap.wrap(note, chars)), fontsize=NOTE_SIZE,
                      color="0.3")


def _legend_above(ax) -> None:
    """The legend over the axes, as wide as the figure: it covers no data. The data's
    entry first (matplotlib lists an error-bar container last); plain words wrapped."""
    handles, labels = ax.get_legend_handles_labels()
    order = sorted(range(len(labels)), key=lambda i: not labels[i].startswith("data"))
    chars = int(ax.figure.get_figwidth() * 72 / (STYLE["legend.fontsize"] * 0.55)) - 8
    ax.figure.legend([handles[i] for i in order], [_wrap_words(labels[i], chars) for i in order],
                     loc="outside upper left", handlelength=1.8)


def _wrap_words(label: str, chars: int) -> str:
    """A legend entry in lines of ``chars``; one holding mathtext (a law) as it is."""
    return label if "$" in label else "\n".join(textwrap.wrap(label, chars))


def _legend_right(ax) -> None:
    """The legend beside the axes (one panel of a history figure): it covers no data."""
    n = len(ax.get_legend_handles_labels()[0])
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), ncols=2 if n > 6 else 1,
              borderaxespad=0.0, handlelength=1.5)


def _save(fig, path: Path) -> list[str]:
    """The PNG (300 dpi) and its vector copy (PDF); the names of both."""
    path = Path(path)
    vector = path.with_suffix(".pdf")
    fig.savefig(path, dpi=DPI)
    fig.savefig(vector)
    plt.close(fig)
    return [path.name, vector.name]


def _wrapped_label(text: str, height_in: float, size: float) -> str:
    """A y-axis label broken into lines that fit the axes' height."""
    chars = max(12, int(height_in * 72 / (size * 0.6)))
    return "\n".join(textwrap.wrap(text, chars))


def law_label(fit, scale: float) -> str:
    """'power law (R² = 0.9999, n = 5)' over the law in mathtext, y in the figure's unit."""
    law = LAWS[fit.law]
    return f"{fit.law} law ({fit_quality(fit)})\n" + law.text(shown_params(fit, scale),
                                                               math=True)


def trend_plot(path, axis, metric, agg, fits, note="") -> list[str]:
    """Data points (mean ± std over realisations) with the best law and the runner-up,
    the laws written in the legend above the axes; where no law explains the data (the
    fits' ``no_trend``), the points alone and the reason. One journal column wide."""
    ylab, scale = columns.label(metric)
    x = agg[axis].to_numpy(dtype=float)
    y = agg[metric].to_numpy(dtype=float) * scale
    with plt.rc_context(STYLE):
        fig, (ax,) = _figure(COLUMN_WIDTH, 3.3)
        std = agg.get(f"{metric}_std")
        if std is not None and np.any(std.to_numpy() > 0):
            ax.errorbar(x, y, yerr=std.to_numpy() * scale, fmt="o", color="k", capsize=2,
                        elinewidth=0.8, label="data (mean ± s.d.)")
        else:
            ax.plot(x, y, "o", color="k", label="data")
        ranked = sorted((f for f in fits if f.ok and f.rank), key=lambda f: f.rank)
        if ranked and ranked[0].best:
            xs = np.linspace(x.min(), x.max(), 200)
            for f, style in zip(ranked[:2], ("-", "--")):
                ax.plot(xs, f.predict(xs) * scale, style, label=law_label(f, scale))
        elif ranked:
            ax.plot([], [], " ", label=ranked[0].no_trend)
        elif fits:
            ax.plot([], [], " ", label=f"no law fitted: {fits[0].message}")
        ax.set_xlabel(columns.label(axis)[0])
        ax.set_ylabel(_wrapped_label(ylab, 2.2, 8))
        _legend_above(ax)
        _note(fig, note)
        return _save(fig, path)


def family_plot(path, axis, by, metric, agg, note="") -> list[str]:
    """The metric (mean over realisations) against one axis, one line per value of a second
    axis: how the two act together (a 2-D grid's interaction), the legend at the right."""
    ylab, scale = columns.label(metric)
    with plt.rc_context(STYLE):
        fig, (ax,) = _figure(COLUMN_WIDTH + 1.2, 2.8)
        for value, rows in agg.groupby(by, sort=True):
            ax.plot(rows[axis].to_numpy(dtype=float), rows[metric].to_numpy(dtype=float) * scale,
                    "o-", label=value_text(by, value))
        ax.set_xlabel(columns.label(axis)[0])
        ax.set_ylabel(_wrapped_label(ylab, 2.2, 8))
        _legend_right(ax)
        _note(fig, note)
        return _save(fig, path)


def bar_plot(path, axis, metric, agg, note="") -> list[str]:
    """Means per value of a choice axis, ± std over realisations where there are several."""
    ylab, scale = columns.label(metric)
    names = [brief(v) for v in agg[axis]]
    with plt.rc_context(STYLE):
        fig, (ax,) = _figure(COLUMN_WIDTH, 3.0)
        std = agg.get(f"{metric}_std")
        err = std.to_numpy() * scale if std is not None and np.any(std.to_numpy() > 0) else None
        ax.bar(names, agg[metric].to_numpy(dtype=float) * scale, color="C0", width=0.6,
               yerr=err, capsize=2 if err is not None else 0)
        if sum(len(n) for n in names) > 40:  # the names would run into each other
            ax.tick_params(axis="x", labelrotation=30)
            for t in ax.get_xticklabels():
                t.set_horizontalalignment("right")
        ax.set_xlabel(columns.label(axis)[0].replace(" [-]", ""))
        ax.set_ylabel(_wrapped_label(ylab, 2.0, 8))
        ax.grid(False, axis="x")
        _note(fig, note)
        return _save(fig, path)


# the code values code_plot draws beside the computed IM, with their legend entries
CODE_LINES = (("im_aashto", "AASHTO LRFD 3.6.2.1", "--"),
              ("im_aashto_std", "AASHTO Standard Spec. 3.8.2.1", (0, (1, 1))),
              ("mu_jtg_d60", "JTG D60-2015 4.3.2 (from f₁)", "-."),
              ("dla_csa_s6", "CSA S6 3.8.4.5.1 (by axles)", (0, (5, 1, 1, 1, 1, 1))))


def code_plot(path, axis, agg, note="") -> list[str]:
    """The computed impact factor IM = DAF − 1 (mean ± s.d. over realisations) against the
    impact factors of the design codes (core/codes.py) over a swept axis; the legend above
    the axes. One journal column wide."""
    x = agg[axis].to_numpy(dtype=float)
    with plt.rc_context(STYLE):
        fig, (ax,) = _figure(COLUMN_WIDTH, 3.4)
        y = agg["im"].to_numpy(dtype=float)
        std = agg.get("im_std")
        if std is not None and np.any(std.to_numpy() > 0):
            ax.errorbar(x, y, yerr=std.to_numpy(), fmt="o-", color="k", capsize=2,
                        elinewidth=0.8, label="data: computed DAF − 1 (mean ± s.d.)")
        else:
            ax.plot(x, y, "o-", color="k", label="data: computed DAF − 1")
        for k, (name, words, style) in enumerate(CODE_LINES):
            if name in agg and np.isfinite(agg[name].to_numpy(dtype=float)).any():
                ax.plot(x, agg[name].to_numpy(dtype=float), ls=style, color=f"C{k}",
                        label=words)
        ax.set_xlabel(columns.label(axis)[0])
        ax.set_ylabel(_wrapped_label("impact factor (DAF − 1) [-]", 2.2, 8))
        _legend_above(ax)
        _note(fig, note)
        return _save(fig, path)


def deck_times(t, x, deck_length: float) -> tuple:
    """(entry, exit) times of vehicle 1's leading contact: x = 0 and x = deck_length (NaN
    where the record does not reach it)."""
    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)

    def crossing(at):
        i = np.flatnonzero(x >= at)
        if i.size == 0:
            return float("nan")
        k = i[0]
        return float(t[k]) if k == 0 else float(np.interp(at, x[k - 1:k + 1], t[k - 1:k + 1]))

    return crossing(0.0), crossing(deck_length)


def history_plot(path, t, x, deck_length, panels, note="") -> list[str]:
    """One scenario against time on the deck (0: vehicle 1's front axle enters), from a
    little before entry to the end of the record, entry and exit marked; one panel per
    quantity, one line per vehicle or axle, each named. panels: [(quantity, [(history
    column, values), ...]), ...]. The full page width."""
    t = np.asarray(t, dtype=float)
    t_in, t_out = deck_times(t, x, deck_length)
    t0 = t_in if np.isfinite(t_in) else t[0]
    lead = 0.1 * ((t_out if np.isfinite(t_out) else t[-1]) - t0)
    keep = t >= t0 - lead
    with plt.rc_context(STYLE):
        fig, axes = _figure(PAGE_WIDTH, 0.6 + 1.45 * len(panels), rows=len(panels))
        for ax, (quantity, lines) in zip(axes, panels):
            c = columns.find(quantity, "history")
            several_vehicles = any("vehicle" in columns.part_words(n) for n, _ in lines[1:])
            for name, y in lines:
                ax.plot(t[keep] - t0, np.asarray(y)[keep] * c.display_scale, lw=0.8,
                        label=_line_name(name, several_vehicles))
            ax.set_title(c.label, loc="left")
            ax.set_ylabel(f"[{columns.pretty(c.shown_unit)}]")
            for when in (t_in, t_out):
                if np.isfinite(when):
                    ax.axvline(when - t0, color="0.4", lw=0.7, ls=":")
            if len(lines) > 1:
                _legend_right(ax)
        _mark_deck(axes[0], t_in - t0, t_out - t0)
        axes[-1].set_xlabel("time after vehicle 1 enters the deck [s]")
        axes[-1].set_xlim(-lead, t[keep][-1] - t0)
        _note(fig, note)
        return _save(fig, path)


def _line_name(column: str, several_vehicles: bool) -> str:
    words = columns.part_words(column) or columns.find(column, "history").label
    if several_vehicles and not words.startswith("vehicle"):
        words = f"vehicle 1, {words}"
    return words


def _mark_deck(ax, entry: float, leave: float) -> None:
    """'entry' and 'exit' as ticks over the top panel's dotted lines."""
    marks = [(w, word) for w, word in ((entry, "entry"), (leave, "front axle exits"))
             if np.isfinite(w)]
    top = ax.secondary_xaxis("top")
    top.set_xticks([w for w, _ in marks], [word for _, word in marks], fontsize=6.5,
                   color="0.3")
    top.tick_params(length=2)


def _finish(fig, ax, path, xlabel, ylabel, title="", grid_which="major") -> list[str]:
    """Labels, grid, legend above and an optional small title over the axes; save."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3, which=grid_which)
    _legend_above(ax)
    if title:
        ax.set_title("\n".join(textwrap.wrap(title, 90)), fontsize=7)
    return _save(fig, path)


def decay_plot(path, t, y, decay, pulse_end, title="") -> list[str]:
    """RPAP plate displacement after the impact, with the fitted centre line and envelope."""
    with plt.rc_context(STYLE):
        fig, (ax,) = _figure(COLUMN_WIDTH * 1.6, 3.6)
        ms = 1e3 * np.asarray(t)
        ax.plot(ms, np.asarray(y) * 1e6, lw=1.0, color="k", label="plate displacement")
        tw = np.linspace(decay.t0, decay.t1, 400)
        centre, env = decay.envelope(tw)
        ax.plot(1e3 * tw, (centre + env) * 1e6, "--", color="C1", lw=1.0,
                label=f"fitted envelope (δ = {decay.log_decrement:.3f})")
        ax.plot(1e3 * tw, (centre - env) * 1e6, "--", color="C1", lw=1.0)
        ax.plot(1e3 * tw, decay.model(tw) * 1e6, ":", color="C0", lw=1.0,
                label=f"fitted decay (f_d = {decay.omega_d / (2 * np.pi):.4g} Hz)")
        ax.axvspan(0, 1e3 * pulse_end, color="0.9", label="half-sine pulse")
        return _finish(fig, ax, path, "time t [ms]", "plate displacement [µm] (down +)", title)


DMA_MARKERS = 500  # DMA points drawn at most: more cost seconds to draw and hide nothing


def master_curve_plot(path, f, E, master, prony, loss=None, title="") -> list[str]:
    """DMA storage modulus, its sigmoidal master curve and the fitted Prony series. Of a
    DMA file longer than DMA_MARKERS rows, every k-th point is drawn (the legend says so;
    the fits use them all)."""
    f = np.asarray(f, dtype=float)
    step = max(1, -(-f.size // DMA_MARKERS))
    every = f" (every {step}th of {f.size:,})" if step > 1 else ""
    f, E = f[::step], np.asarray(E)[::step]
    loss = None if loss is None else np.asarray(loss)[::step]
    with plt.rc_context(STYLE):
        fig, (ax,) = _figure(COLUMN_WIDTH * 1.6, 3.6)
        ax.loglog(f, np.asarray(E) / 1e6, "o", color="k",
                  label=f"DMA storage modulus E'{every}")
        fs = np.logspace(np.log10(min(f)) - 1, np.log10(max(f)) + 1, 300)
        ax.loglog(fs, master.storage(fs) / 1e6, "-", color="C0",
                  label=f"sigmoidal master curve (R² = {master.r2:.4f})")
        ax.loglog(fs, prony.storage(fs) / 1e6, "--", color="C1",
                  label=f"Prony series ({len(prony.taus)} terms)")
        if loss is not None:
            ax.loglog(f, np.asarray(loss) / 1e6, "s", color="0.5", ms=4,
                      label="DMA loss modulus E''")
            ax.loglog(fs, prony.loss(fs) / 1e6, ":", color="C2", label="Prony E''")
        return _finish(fig, ax, path, "frequency f [Hz]", "modulus [MPa]", title,
                       grid_which="both")


def sensitivity_plot(path, metric, table, note="") -> list[str]:
    """First-order and total Sobol indices of one metric per input, with their 95 %
    intervals (report/sensitivity.py)."""
    names = [brief(v) for v in table["input"]]
    pos = np.arange(len(names))
    with plt.rc_context(STYLE):
        fig, (ax,) = _figure(COLUMN_WIDTH, 3.0)
        for k, (col, label) in enumerate((("S1", "first order S1"), ("ST", "total ST"))):
            ax.bar(pos + (k - 0.5) * 0.38, table[col].to_numpy(dtype=float), width=0.38,
                   color=f"C{k}", yerr=table[f"{col}_conf"].to_numpy(dtype=float),
                   capsize=2, label=label)
        ax.set_xticks(pos, names)
        ax.axhline(0.0, color="0.3", linewidth=0.5)
        ax.set_ylabel(_wrapped_label(f"Sobol index of {columns.label(metric)[0]}", 2.0, 8))
        ax.set_xlabel("input")
        ax.grid(False, axis="x")
        _legend_above(ax)
        _note(fig, note)
        return _save(fig, path)


def distribution_plot(path, metric, x, note="") -> list[str]:
    """A metric's histogram (density) over its empirical CDF, over the scenarios."""
    ylab, scale = columns.label(metric)
    x = np.sort(np.asarray(x, dtype=float)[np.isfinite(x)]) * scale
    with plt.rc_context(STYLE):
        fig, (top, bottom) = _figure(COLUMN_WIDTH, 4.0, rows=2)
        top.hist(x, bins=min(50, max(5, int(np.sqrt(x.size)))), density=True, color="C0",
                 alpha=0.8)
        top.set_ylabel("density")
        bottom.step(x, np.arange(1, x.size + 1) / x.size, where="post", color="C1")
        bottom.set_ylabel("ECDF")
        bottom.set_ylim(0.0, 1.0)
        bottom.set_xlabel(ylab)
        _note(fig, note)
        return _save(fig, path)
