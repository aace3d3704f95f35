"""The figure and table of README.md from a run of seed004_arch.toml:

    vpbi run examples/arch_bridge/seed004_arch.toml --out results/seed004_arch
    python examples/arch_bridge/plot_responses.py results/seed004_arch

DAF, peak deck velocity and acceleration at the mid-point (108 m) against speed, for each
ISO class and direction: the mean over the road realisations with its standard error
(σ/√n) as error bars. Writes seed004_arch_responses.png beside this script and prints the
table (markdown)."""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

SPEED, DIRECTION, CLASS = "traffic[*].speed_kmh", "traffic[1].direction", "roughness.class"
PANELS = [("daf", "DAF [-]", 1.0), ("max_midspan_velocity", "peak velocity [mm/s]", 1e3),
          ("max_midspan_acceleration", "peak acceleration [m/s²]", 1.0)]


def mean_and_error(summary: pd.DataFrame, column: str) -> pd.DataFrame:
    """Mean and standard error of ``column`` over the realisations of each grid point."""
    g = summary.groupby([DIRECTION, CLASS, SPEED])[column]
    return pd.DataFrame({"mean": g.mean(), "se": g.std() / np.sqrt(g.count())})


def main(results: Path) -> None:
    summary = pd.read_parquet(results / "summary.parquet")
    summary = summary[summary["status"] == "ok"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for ax, (column, label, scale) in zip(axes, PANELS):
        stats = mean_and_error(summary, column)
        for (direction, cls), part in stats.groupby(level=[0, 1]):
            speeds = part.index.get_level_values(2)
            ax.errorbar(speeds, scale * part["mean"], yerr=scale * part["se"], capsize=3,
                        marker="o" if direction == "+x" else "s",
                        ls="-" if direction == "+x" else "--",
                        label=f"class {cls}, {'same' if direction == '+x' else 'opposite'}")
        ax.set_xlabel("speed [km/h]")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    n = int(summary["realization"].nunique())
    axes[0].legend(fontsize=7)
    fig.suptitle(f"two quarter trucks over the arch bridge, mid-point (108 m): mean of {n} "
                 f"roads ± standard error")
    fig.tight_layout()
    fig.savefig(Path(__file__).with_name("seed004_arch_responses.png"), dpi=110)
    daf = mean_and_error(summary, "daf")
    acc = mean_and_error(summary, "max_midspan_acceleration")
    print("| speed [km/h] | DAF same A / B / C | DAF opposite A / B / C | acc. same A / B / C "
          "[m/s²] | acc. opposite A / B / C [m/s²] |")
    print("|---|---|---|---|---|")
    for v in sorted(summary[SPEED].unique()):
        cells = []
        for table, fmt in ((daf, "{:.3f} ± {:.3f}"), (acc, "{:.3f}")):
            for direction in ("+x", "-x"):
                cells.append(" / ".join(
                    fmt.format(*table.loc[(direction, c, v)]) for c in "ABC"))
        print(f"| {v:g} | {cells[0]} | {cells[1]} | {cells[2]} | {cells[3]} |")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
