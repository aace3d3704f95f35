"""The `vpbi` command. Each command: load -> call -> print. Exit codes: 0 ok, 1 some
scenarios failed (recorded with reasons), 2 bad input. Machine-readable output (--json) on
stdout; progress and warnings on stderr only."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import List, Optional

import typer

from . import __version__
from .case import Case, CaseError, load_case

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Parametric studies of vehicle-pavement-bridge interaction (VPBI).")


def _err(msg: str) -> None:
    typer.echo(f"error: {msg}", err=True)


def _bad_input(exc: CaseError):
    for line in str(exc).splitlines():
        _err(line)
    raise typer.Exit(2)


def _warn(lines, quiet: bool):
    if quiet:
        return
    for w in lines:
        typer.echo(f"warning: {w}", err=True)


class _Progress:
    def __init__(self, enabled: bool):
        self.enabled = enabled

    def __call__(self, done: int, total: int):
        if not self.enabled:
            return
        width = 30
        fill = int(width * done / max(total, 1))
        sys.stderr.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {done}/{total} batches")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()


@app.command()
def run(
    case_file: Path = typer.Argument(..., help="case file (TOML)"),
    out: Optional[Path] = typer.Option(None, "--out", help="results folder "
                                       "(default results/<study.name>)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace existing results"),
    resume: bool = typer.Option(False, "--resume", help="finish an interrupted run"),
    workers: int = typer.Option(1, "--workers", min=1, help="worker processes"),
    batch_size: int = typer.Option(256, "--batch-size", min=1, help="scenarios per batch"),
    set_: List[str] = typer.Option([], "--set", help="override a key: --set bridge.span=30"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress or warnings"),
    as_json: bool = typer.Option(False, "--json", help="machine-readable summary on stdout"),
):
    """Expand the sweep grid, solve every scenario, write Parquet results."""
    from .runner import make_plan, run_plan

    try:
        loaded = load_case(case_file, set_)
        plan = make_plan(loaded)
        _warn(plan.warnings, quiet)
        out_dir = out or Path("results") / loaded.case.study.name
        show = (not quiet) and sys.stderr.isatty()
        outcome = run_plan(plan, out_dir, overwrite, resume, workers, batch_size,
                           _Progress(show))
    except CaseError as exc:
        _bad_input(exc)
    info = {
        "study": loaded.case.study.name,
        "out_dir": str(outcome.out_dir),
        "summary": str(outcome.out_dir / "summary.parquet"),
        "histories": str(outcome.out_dir / "histories.parquet")
        if "histories" in outcome.rows else None,
        "scenarios": outcome.n_scenarios,
        "failed": outcome.n_failed,
        "failures": outcome.failures,
        "batches": outcome.batches,
        "skipped_batches": outcome.skipped_batches,
        "wall_time_s": round(outcome.wall_time, 3),
        "warnings": plan.warnings,
    }
    if as_json:
        typer.echo(json.dumps(info))
    elif sys.stdout.isatty() or not quiet:
        typer.echo(f"{info['study']}: {outcome.n_scenarios} scenarios "
                   f"({outcome.n_failed} failed) in {outcome.wall_time:.1f} s -> {out_dir}")
        for f in outcome.failures[:10]:
            typer.echo(f"  case {f['case_id']}: {f['reason']}", err=True)
    raise typer.Exit(1 if outcome.n_failed else 0)


@app.command()
def validate(
    case_file: Path = typer.Argument(..., help="case file (TOML)"),
    set_: List[str] = typer.Option([], "--set", help="override a key: --set bridge.span=30"),
    as_json: bool = typer.Option(False, "--json", help="machine-readable result on stdout"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no warnings"),
):
    """Check the case (schema and physics), report grid size and estimated work; no solve."""
    from .runner import STEPS_PER_SECOND, make_plan

    try:
        loaded = load_case(case_file, set_)
        plan = make_plan(loaded)
    except CaseError as exc:
        _bad_input(exc)
    _warn(plan.warnings, quiet)
    est = plan.total_steps / STEPS_PER_SECOND
    info = {"case_file": str(case_file), "study": loaded.case.study.name, "valid": True,
            "grid_points": plan.grid.size, "realizations": plan.realizations,
            "scenarios": plan.n_scenarios, "axes": [a.name for a in plan.grid.axes],
            "scenario_steps": plan.total_steps, "estimated_solve_s": round(est, 2),
            "warnings": plan.warnings}
    if as_json:
        typer.echo(json.dumps(info))
    else:
        axes = ", ".join(f"{a.name}[{len(a.values)}]" for a in plan.grid.axes) or "none"
        typer.echo(f"{case_file}: valid. study '{info['study']}', axes {axes} "
                   f"({plan.grid.combine}), {plan.n_scenarios} scenarios, "
                   f"{plan.total_steps:,} time steps, about {est:.1f} s of solving")


@app.command()
def report(
    results_dir: Path = typer.Argument(..., help="results folder (or a folder of them)"),
    out: Optional[Path] = typer.Option(None, "--out", help="report folder "
                                       "(default RESULTS_DIR/report)"),
    axis: Optional[str] = typer.Option(None, "--axis", help="axis to fit along"),
    at: List[str] = typer.Option([], "--at", help="fix another axis: --at speed_kmh=90"),
    metrics: Optional[str] = typer.Option(None, "--metrics", help="comma-separated metrics"),
    laws: str = typer.Option("linear,exponential,power,quadratic", "--laws",
                             help="comma-separated laws to try"),
    fmt: str = typer.Option("md", "--format", help="md or html (html also writes md)"),
    no_histories: bool = typer.Option(False, "--no-histories",
                                      help="report without time-history plots"),
    as_json: bool = typer.Option(False, "--json", help="machine-readable summary on stdout"),
):
    """Fit trend laws (linear, exponential, power, quadratic), write tables, plots, report.md."""
    from .report_io import find_studies, make_report

    if fmt not in ("md", "html"):
        _err(f"--format {fmt}: allowed: md, html")
        raise typer.Exit(2)
    try:
        studies = find_studies(results_dir)
        if len(studies) > 1 and out is not None:
            raise CaseError("--out cannot be used with a folder of several studies")
        reports = [make_report(st, out, axis, at,
                               metrics.split(",") if metrics else None,
                               [x.strip() for x in laws.split(",") if x.strip()], fmt,
                               not no_histories) for st in studies]
    except CaseError as exc:
        _bad_input(exc)
    if as_json:
        typer.echo(json.dumps(reports if len(reports) > 1 else reports[0], default=str))
        return
    for rep in reports:
        typer.echo(f"{rep['study']}: report in {rep['out_dir']}/report.md")
        rows = rep["best"]
        if not rows:
            continue
        w1 = max(len(r["axis"]) for r in rows)
        w2 = max(len(r["metric"]) for r in rows)
        typer.echo(f"  {'axis':<{w1}}  {'metric':<{w2}}  {'R²':>7}  best law   [trend]")
        for r in rows:
            r2 = f"{r['R²']:.4f}" if r["R²"] == r["R²"] else "   –   "
            typer.echo(f"  {r['axis']:<{w1}}  {r['metric']:<{w2}}  {r2:>7}  {r['best law']}"
                       + (f"   [{r['trend']}]" if r["trend"] else ""))


@app.command()
def schema():
    """Print the JSON Schema of case files (for editor completion)."""
    typer.echo(json.dumps(Case.model_json_schema(by_alias=True), indent=2))


STARTER = '''# vpbi case file: a quarter truck crossing a simply supported bridge.
# SI units unless the key name says otherwise. `vpbi validate {name}` checks it.

[study]
name = "{stem}"
description = "starter study: mid-span response against span"

[vehicle]
model = "quarter_car"        # moving_force | moving_mass | sprung_mass | quarter_car
speed_kmh = 90.0             # or speed = 25.0 (m/s); exactly one of the two
body_mass = 4500.0           # kg, sprung mass (seed 004 quarter truck)
axle_mass = 650.0            # kg, unsprung mass
suspension_stiffness = 5.7e5 # N/m
suspension_damping = 2.1e4   # N s/m
tire_stiffness = 3.0e6       # N/m
tire_damping = 0.0           # N s/m

[pavement]
model = "spring_damper"      # spring_damper | rigid
stiffness = 1.27e10          # K_p, N/m^3
damping = 5.0e7              # C_p, N s/m^3
contact_length = 0.2         # m along travel; 0 = point contact
contact_width = 0.2          # m
thickness = 0.10             # m, asphalt layer (contact mass = density * thickness * area)
density = 2400.0             # kg/m^3

[bridge]
span = 25.0                  # m
flexural_rigidity = 4.87e10  # EI, N m^2 (or elastic_modulus + second_moment)
mass_per_length = 18358.0    # kg/m
damping_ratio = 0.02         # modal damping ratio
modes = 5                    # odd modes 1, 3, 5 carry the mid-span response

[roughness]
class = "B"                  # smooth | A..H (ISO 8608), or profile_file = "x_elev.csv"
seed = 1
realizations = 1

[solver]
dt = 0.0005                  # s (dt <= T/2 of the highest mode is required, T/10 advised)
approach_length = 0.0        # m of road before the deck
free_vibration = 0.0         # s after the vehicle leaves

[output]
histories = true
decimate = 1

[sweep]
span = [20.0, 25.0, 30.0, 35.0, 40.0]
'''


@app.command()
def init(
    name: str = typer.Argument("my_case", help="case name (file NAME.toml)"),
    force: bool = typer.Option(False, "--force", help="overwrite an existing file"),
):
    """Write a commented starter case file."""
    path = Path(name if name.endswith(".toml") else f"{name}.toml")
    if path.exists() and not force:
        _err(f"{path}: already exists; use --force to overwrite it or choose another name")
        raise typer.Exit(2)
    stem = "".join(c if (c.isalnum() or c in "_.-") else "_" for c in path.stem) or "study"
    path.write_text(STARTER.format(name=path.name, stem=stem))
    typer.echo(f"wrote {path}")


def _version_callback(value: bool):
    if value:
        typer.echo(f"vpbi {__version__}")
        raise typer.Exit()


@app.callback()
def _main(version: bool = typer.Option(False, "--version", callback=_version_callback,
                                       is_eager=True, help="show the version and exit")):
    pass


def main():  # console-script entry point
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    app()


if __name__ == "__main__":
    main()
