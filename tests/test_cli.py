"""The vpbi command end to end: shipped cases, results contract, bad input, resume."""

import json
from pathlib import Path

import numba
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from conftest import MINIMAL_CASE, Interrupt, interrupt_after, invoke, write

from vpbi_cli.study.schema import load_case
from vpbi_cli.run.executor import run_plan
from vpbi_cli.run.plan import make_plan

ROOT = Path(__file__).resolve().parents[1]
CASES = sorted((ROOT / "cases").glob("*.toml"))

SUMMARY_COLUMNS = ["case_id", "realization", "status", "max_midspan_displacement",
                   "t_max_midspan_displacement", "max_midspan_acceleration",
                   "max_body_acceleration", "max_tire_force", "min_tire_force",
                   "max_pavement_deformation", "static_midspan_displacement", "daf", "dlc"]
HISTORY_COLUMNS = ["case_id", "t", "x", "midspan_displacement", "midspan_acceleration",
                   "midspan_moment", "body_displacement", "body_acceleration", "tire_force",
                   "pavement_force", "pavement_deformation", "midspan_velocity"]

MINIMAL = MINIMAL_CASE


@pytest.mark.parametrize("case", CASES, ids=[c.stem for c in CASES])
def test_every_shipped_case_runs_and_reads_back(case, tmp_path):
    out = tmp_path / case.stem
    r = invoke("run", case, "--out", out, "--json", "--quiet")
    assert r.exit_code == 0, r.stderr + r.stdout
    info = json.loads(r.stdout)
    s = pd.read_parquet(out / "summary.parquet")
    h = pd.read_parquet(out / "histories.parquet")
    assert info["scenarios"] == len(s) and info["failed"] == 0
    assert set(SUMMARY_COLUMNS) <= set(s.columns)
    # the speed and the span once each: their fixed column, or an axis that holds them
    from vpbi_cli.run.columns import SAME_AS_FIXED

    assert {"speed", "span"} <= {SAME_AS_FIXED.get(c, c) for c in s.columns}
    assert set(HISTORY_COLUMNS) <= set(h.columns)
    # every column of both files carries its unit from the column contract
    for name in ("summary", "histories"):
        schema = pq.read_schema(out / f"{name}.parquet")
        bare = [f.name for f in schema if not (f.metadata or {}).get(b"unit")]
        assert not bare, (name, bare)
    assert (s["status"] == "ok").all()
    assert s["case_id"].is_unique and sorted(h["case_id"].unique()) == sorted(s["case_id"])
    grid = json.loads((out / "manifest.json").read_text())["grid"]
    for axis in grid["axes"]:
        cols = ["contact_length", "contact_width"] if axis == "contact_patch" else [axis]
        assert set(cols) <= set(s.columns)
    # the DAF is checked against a closed form in test_moving_force_daf_matches_fryba
    meta = pq.read_schema(out / "summary.parquet").field("max_tire_force").metadata
    assert meta[b"unit"] == b"N"
    # the resolved case is re-runnable as it is
    r2 = invoke("run", out / "case.toml", "--out", tmp_path / "again", "--quiet")
    assert r2.exit_code == 0, r2.stderr
    s2 = pd.read_parquet(tmp_path / "again" / "summary.parquet")
    pd.testing.assert_frame_equal(s, s2)


def fryba_daf(v, L, EI, mbar, P, n_modes=199):
    """DAF at mid-span of an undamped simply supported beam under a constant force P moving
    at v (Frýba): w(L/2, t) = Σ_n q_n(t) sin(nπ/2), q_n = 2P/(m̄L(ω_n² − Ω_n²)) [sin Ω_n t −
    (Ω_n/ω_n) sin ω_n t], ω_n = (nπ/L)² √(EI/m̄), Ω_n = nπv/L, maximised over the crossing
    0 ≤ t ≤ L/v and divided by the static P L³/(48 EI)."""
    t = np.linspace(0.0, L / v, 100001)
    w = np.zeros_like(t)
    for n in range(1, n_modes + 1, 2):
        om, Om = (n * np.pi / L) ** 2 * np.sqrt(EI / mbar), n * np.pi * v / L
        w += (2 * P / (mbar * L * (om**2 - Om**2)) * (np.sin(Om * t) - Om / om * np.sin(om * t))
              * np.sin(n * np.pi / 2))
    return w.max() / (P * L**3 / (48 * EI))


def test_moving_force_daf_matches_fryba(tmp_path):
    # a point force 5150 g on an undamped 20 m span (f1 = 6.40 Hz) at 72, 108, 144 km/h, run
    # at the default resolution (modes and dt "auto", generalized-α): the DAF column
    # against Frýba's series, 1.0579, 1.0908, 1.1714; the auto dt aims at 0.5 %, the runs
    # are within 0.03 %
    p = write(tmp_path, """
[study]
name = "fryba"
[vehicle]
model = "moving_force"
body_mass = 5150.0
speed_kmh = 72.0
[pavement]
model = "rigid"
contact_length = 0.0
contact_width = 0.0
[bridge]
span = 20.0
flexural_rigidity = 4.87e10
mass_per_length = 18358.0
damping_ratio = 0.0
[output]
histories = false
[sweep]
speed_kmh = [72.0, 108.0, 144.0]
""")
    r = invoke("run", p, "--out", tmp_path / "o", "-q")
    assert r.exit_code == 0, r.stdout + r.stderr
    s = pd.read_parquet(tmp_path / "o" / "summary.parquet")
    L, EI, mbar, P = 20.0, 4.87e10, 18358.0, 5150.0 * 9.81
    assert len(s) == 3
    np.testing.assert_allclose(s["static_midspan_displacement"], P * L**3 / (48 * EI),
                               rtol=1e-9)
    assert list(s["speed_kmh"]) == [72.0, 108.0, 144.0]
    for kmh, daf in zip(s["speed_kmh"], s["daf"]):
        assert daf == pytest.approx(fryba_daf(kmh / 3.6, L, EI, mbar, P), rel=2e-3), kmh


def test_static_column_matches_closed_form(tmp_path):
    p = write(tmp_path, MINIMAL + '[sweep]\nspan = [15.0, 20.0]\n')
    assert invoke("run", p, "--out", tmp_path / "o", "-q").exit_code == 0
    s = pd.read_parquet(tmp_path / "o" / "summary.parquet")
    # quarter car + contact plate weight (4500 + 650 + 2400*0.1*0.04) g L^3 / (48 EI)
    W = (4500 + 650 + 9.6) * 9.81
    np.testing.assert_allclose(s["static_midspan_displacement"],
                               W * s["span"] ** 3 / (48 * 4.87e10), rtol=1e-9)


def test_json_run_summary_and_exit_codes(tmp_path):
    p = write(tmp_path, MINIMAL)
    r = invoke("run", p, "--out", tmp_path / "o", "--json")
    assert r.exit_code == 0
    info = json.loads(r.stdout)
    assert info["scenarios"] == 1 and info["failed"] == 0
    assert Path(info["summary"]).exists() and Path(info["histories"]).exists()
    assert "wall_time_s" in info


def test_failing_scenario_recorded_exit_1(tmp_path):
    # β = 0 (explicit) at dt = 1 ms cannot integrate the stiff contact plate: that point
    # fails, the other finishes
    p = write(tmp_path, MINIMAL + '[sweep]\n"solver.newmark_beta" = [0.25, 0.0]\n')
    r = invoke("run", p, "--out", tmp_path / "o", "--json", "-q", "--set",
               "solver.scheme=newmark")
    assert r.exit_code == 1
    info = json.loads(r.stdout)
    assert info["failed"] == 1 and info["failures"][0]["case_id"] == 1
    s = pd.read_parquet(tmp_path / "o" / "summary.parquet")
    assert s.loc[0, "status"] == "ok" and s.loc[1, "status"].startswith("failed:")
    assert np.isnan(s.loc[1, "max_midspan_displacement"])


def test_existing_results_are_not_overwritten(tmp_path):
    p = write(tmp_path, MINIMAL)
    out = tmp_path / "o"
    assert invoke("run", p, "--out", out, "-q").exit_code == 0
    before = (out / "summary.parquet").read_bytes()
    r = invoke("run", p, "--out", out, "-q", "--set", "bridge.span=30")
    assert r.exit_code == 2 and "--overwrite" in r.stderr
    assert (out / "summary.parquet").read_bytes() == before
    r = invoke("run", p, "--out", out, "-q", "--set", "bridge.span=30", "--overwrite")
    assert r.exit_code == 0
    assert pd.read_parquet(out / "summary.parquet")["span"].iloc[0] == 30.0


def test_resume_after_interruption_has_no_lost_or_duplicate_rows(tmp_path):
    p = write(tmp_path, MINIMAL + '[sweep]\nspan = { start = 10.0, stop = 30.0, step = 2.5 }\n')
    ref = tmp_path / "ref"
    assert invoke("run", p, "--out", ref, "-q", "--batch-size", "2").exit_code == 0

    out = tmp_path / "o"
    with pytest.raises(Interrupt):
        run_plan(make_plan(load_case(p)), out, batch_size=2, progress=interrupt_after(2))
    assert not (out / "summary.parquet").exists()
    man = json.loads((out / "manifest.json").read_text())
    # batches 0, 1 and one in flight that finished (run/executor: two at once), which is
    # recorded too: the manifest counts every batch on disk
    kept = len(list((out / "parts" / "summary").glob("part-*.parquet")))
    assert man["batches_done"] == list(range(kept)) and man["status"] == "running"
    r = invoke("run", p, "--out", out, "--resume", "--json", "-q", "--batch-size", "2")
    assert r.exit_code == 0, r.stderr
    assert kept >= 2 and json.loads(r.stdout)["skipped_batches"] == kept
    a = pd.read_parquet(ref / "summary.parquet")
    b = pd.read_parquet(out / "summary.parquet")
    pd.testing.assert_frame_equal(a, b)
    ha = pd.read_parquet(ref / "histories.parquet")
    hb = pd.read_parquet(out / "histories.parquet")
    pd.testing.assert_frame_equal(ha, hb)
    # resuming with another case is refused
    r = invoke("run", p, "--out", out, "--resume", "--set", "bridge.modes=3")
    assert r.exit_code == 2 and "different case" in r.stderr


def test_workers_give_the_same_results(tmp_path):
    p = write(tmp_path, MINIMAL + '[roughness]\nclass = "C"\nrealizations = 3\n'
              '[sweep]\nspan = [15.0, 20.0]\n')
    assert invoke("run", p, "--out", tmp_path / "a", "-q", "--batch-size", "2").exit_code == 0
    r = invoke("run", p, "--out", tmp_path / "b", "-q", "--batch-size", "2", "--workers", "2")
    assert r.exit_code == 0, r.stderr
    a = pd.read_parquet(tmp_path / "a" / "summary.parquet")
    b = pd.read_parquet(tmp_path / "b" / "summary.parquet")
    pd.testing.assert_frame_equal(a, b)
    assert list(a["realization"]) == [0, 1, 2, 0, 1, 2]
    # realisations differ, same seed reproduces
    assert a["max_tire_force"].nunique() > 1


def test_profile_file_and_set_overrides(tmp_path):
    x = np.arange(-2.0, 40.0, 0.05)
    np.savetxt(tmp_path / "road.csv", np.c_[x, 0.003 * np.sin(2 * np.pi * x / 5)],
               delimiter=",", header="x,elevation", comments="")
    p = write(tmp_path, MINIMAL + '[roughness]\nprofile_file = "road.csv"\n')
    r = invoke("run", p, "--out", tmp_path / "o", "-q", "--set", "vehicle.speed_kmh=36")
    assert r.exit_code == 0, r.stderr
    s = pd.read_parquet(tmp_path / "o" / "summary.parquet")
    assert s["speed"].iloc[0] == pytest.approx(10.0)
    assert s["dlc"].iloc[0] > 0.01  # the wavy road excites the tyre


def test_validate_schema_init(tmp_path, monkeypatch):
    r = invoke("validate", CASES[0], "--json", "-q")
    assert r.exit_code == 0 and json.loads(r.stdout)["valid"] is True
    schema = json.loads(invoke("schema").stdout)
    assert "vehicle" in schema["properties"]
    monkeypatch.chdir(tmp_path)
    assert invoke("init", "starter").exit_code == 0
    assert invoke("validate", "starter.toml", "-q").exit_code == 0
    r = invoke("init", "starter")
    assert r.exit_code == 2 and "already exists" in r.stderr


def test_dt_beyond_a_tenth_of_the_top_mode_only_warns(tmp_path):
    # mode 4 of 20 m: T = 2π/((4π/20)² √(EI/m̄)) = 0.0153 s; dt = 0.002 s > T/10
    p = write(tmp_path, MINIMAL.replace("dt = 0.001", "dt = 0.002"))
    r = invoke("validate", p)
    assert r.exit_code == 0 and "warning:" in r.stderr and "bridge mode 4" in r.stderr


BAD = [
    ("malformed", "[vehicle\nspeed = 3", "malformed TOML"),
    ("unknown key", MINIMAL + "[output]\nhistory = true\n", "output.history: unknown key"),
    ("wrong type", MINIMAL.replace("span = 20.0", 'span = "long"'), "bridge.span"),
    ("range missing stop", MINIMAL + "[sweep]\nspan = { start = 10.0, step = 5.0 }\n",
     "sweep.span: a range needs start, stop"),
    ("both speeds", MINIMAL.replace("speed_kmh = 72.0", "speed_kmh = 72.0\nspeed = 20.0"),
     "both are set"),
    ("no speed", MINIMAL.replace("speed_kmh = 72.0", ""), "neither is set"),
    ("negative mass", MINIMAL.replace("speed_kmh = 72.0", "speed_kmh = 72.0\nbody_mass = -1"),
     "vehicle.body_mass: Input should be greater than 0"),
    ("zero span", MINIMAL.replace("span = 20.0", "span = 0"), "bridge.span"),
    ("negative stiffness", MINIMAL + "[pavement]\nstiffness = -5e9\n", "pavement.stiffness"),
    ("modes < 1", MINIMAL.replace("modes = 4", "modes = 0"), "bridge.modes"),
    ("dt too long", MINIMAL.replace("dt = 0.001", 'dt = 0.01\nscheme = "newmark"\n'
                                                  'newmark_beta = 0.0'),
     "solver.dt: 0.01 s cannot"),
    ("unknown class", MINIMAL + '[roughness]\nclass = "Q"\n', "roughness.class"),
    ("missing profile", MINIMAL + '[roughness]\nprofile_file = "nope.csv"\n',
     "profile file not found"),
    ("zip unequal", MINIMAL.replace('speed_kmh = 72.0', '') +
     '[sweep]\ncombine = "zip"\nspan = [10.0, 20.0]\nspeed_kmh = [36.0]\n', "equal length"),
    ("unknown axis", MINIMAL + '[sweep]\n"bridge.colour" = [1.0]\n', "sweep.bridge.colour"),
    ("bad sweep value", MINIMAL + '[sweep]\nspan = [10.0, -5.0]\n', "sweep point 1"),
]


@pytest.mark.parametrize("name,text,expect", BAD, ids=[b[0] for b in BAD])
def test_bad_input_clear_message_exit_2(name, text, expect, tmp_path):
    p = write(tmp_path, text)
    for cmd in ("validate", "run"):
        r = invoke(cmd, p, "--out", tmp_path / "o") if cmd == "run" else invoke(cmd, p)
        assert r.exit_code == 2, (name, r.stdout, r.stderr)
        assert expect in r.stderr, (name, r.stderr)
        assert str(p) in r.stderr  # names the file
        assert "Traceback" not in r.stderr + r.stdout
    assert not (tmp_path / "o").exists()  # nothing written for bad input


def test_continuous_spans_and_preset_from_case(tmp_path):
    p = write(tmp_path, '[vehicle]\npreset = "three_axle"\nspeed_kmh = 60.0\n'
              '[bridge]\nspans = [20.0, 20.0]\nmodes = 4\n[solver]\ndt = 0.001\n')
    r = invoke("run", p, "--out", tmp_path / "o", "-q")
    assert r.exit_code == 0, r.stderr
    s = pd.read_parquet(tmp_path / "o" / "summary.parquet")
    assert {"max_span2_mid_displacement", "max_span2_mid_acceleration"} <= set(s.columns)
    assert s["span"].iloc[0] == 40.0  # total deck length
    r = invoke("validate", write(tmp_path, '[vehicle]\nspeed = 10.0\n[bridge]\n'
                                 'spans = [20.0, 20.0]\nsupport_stiffness = [1e9, 1e9]\n',
                                 "bad.toml"))
    assert r.exit_code == 2 and "support_stiffness needs 1 positive" in r.stderr


def test_a_first_run_says_it_is_compiling(tmp_path, monkeypatch):
    """Without numba's cached kernel the first solve compiles for a minute or more: a line on
    stderr says so before it starts (not with --quiet)."""
    import vpbi_cli.cli as cli

    monkeypatch.setattr(cli, "kernels_compiled", lambda: False)
    r = invoke("run", write(tmp_path, MINIMAL), "--out", tmp_path / "o")
    assert r.exit_code == 0 and "compiling the solver kernels, first run only" in r.stderr
    r = invoke("run", write(tmp_path, MINIMAL), "--out", tmp_path / "q", "-q")
    assert r.exit_code == 0 and "compiling" not in r.stderr


def test_run_freezes_the_start_up_objects_before_solving(tmp_path, monkeypatch):
    """vpbi run calls gc.freeze() once, after the plan is made and before the first batch
    (the garbage collector then no longer walks the imported modules in every full
    collection, which held the GIL for 27 of issue 14's 450 ms), and the run completes."""
    import vpbi_cli.cli as cli
    from vpbi_cli.run import executor

    order = []
    real_run = executor.run_plan
    monkeypatch.setattr(cli.gc, "freeze", lambda: order.append("freeze"))
    monkeypatch.setattr(executor, "run_plan",
                        lambda *a, **k: order.append("run") or real_run(*a, **k))
    r = invoke("run", write(tmp_path, MINIMAL), "--out", tmp_path / "o", "-q")
    assert r.exit_code == 0 and order == ["freeze", "run"]


def test_a_kernel_first_needed_later_says_it_is_compiling(tmp_path, monkeypatch):
    """With a kernel cached (not a fresh install) but not the one this case needs, the
    solver announces that kernel as it compiles it (not with --quiet); the hook is gone
    after the run."""
    import vpbi_cli.cli as cli
    from vpbi_cli.core import solver

    monkeypatch.setattr(cli, "kernels_compiled", lambda: True)
    monkeypatch.setattr(solver, "_uncompiled", lambda kernel, last=None: True)
    # (eight scenarios fill a lane group enough for the lane kernel: solver.LANE_MIN_FILL;
    # one alone runs in the general kernel)
    eight = MINIMAL + "[sweep]\nspeed_kmh = {start = 40, stop = 110, num = 8}\n"
    r = invoke("run", write(tmp_path, eight), "--out", tmp_path / "o")
    assert r.exit_code == 0
    assert "compiling the solver's lane kernel (about 15 s), first use only" in r.stderr
    assert "general kernel" not in r.stderr
    assert solver.compile_notice is None
    r = invoke("run", write(tmp_path, MINIMAL), "--out", tmp_path / "p")
    assert r.exit_code == 0 and "compiling the solver's general kernel" in r.stderr
    assert "lane kernel" not in r.stderr
    r = invoke("run", write(tmp_path, MINIMAL), "--out", tmp_path / "q", "-q")
    assert r.exit_code == 0 and "compiling" not in r.stderr
    # a kernel this process has loaded is not announced again
    monkeypatch.undo()
    assert not solver._uncompiled(solver.lanes.integrate_group)
    # ... for the contact count it was loaded for; another count is compiled on its first
    # use (core/lanes.py) and is announced (29 contacts: no case here has them; a stream
    # of the shipped presets can reach 7)
    one, many = (numba.typeof((0,) * n) for n in (1, 29))
    assert not solver._uncompiled(solver.lanes.integrate_group, one)
    assert solver._uncompiled(solver.lanes.integrate_group, many)


def test_the_cli_runs_without_click_installed(tmp_path):
    """A base install has no click where typer carries its own copy (typer 0.29 does):
    `vpbi validate` and a bad case (exit 2 through _guarded) in a process where importing
    click fails. (Skipped where typer itself is built on click.)"""
    import subprocess
    import sys

    probe = subprocess.run([sys.executable, "-c", "import sys, typer; "
                            "print('click' in sys.modules)"], capture_output=True, text=True)
    if probe.stdout.strip() == "True":
        pytest.skip("this typer imports click")
    good = write(tmp_path, MINIMAL_CASE)
    bad = tmp_path / "bad.toml"
    bad.write_text(MINIMAL_CASE.replace("span = 20.0", "span = -3.0"))
    code = ("import sys; sys.modules['click'] = None; from vpbi_cli.cli import main; "
            "sys.argv = ['vpbi', 'validate', sys.argv[1]]; main()")
    ok = subprocess.run([sys.executable, "-c", code, str(good)], capture_output=True,
                        text=True)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    no = subprocess.run([sys.executable, "-c", code, str(bad)], capture_output=True, text=True)
    assert no.returncode == 2 and "Traceback" not in no.stderr, no.stdout + no.stderr
    assert "bridge.span" in no.stderr


def test_the_command_line_starts_without_the_schema_or_numba():
    # `vpbi --help` took 0.64 s: importing the CLI imported the case schema, which imported
    # every model and numba; now they load only where a command needs them (0.1 s)
    import subprocess
    import sys

    code = ("import sys, vpbi_cli.cli; "
            "print(sorted(m for m in ('numba', 'vpbi_cli.study.schema', 'pyarrow', 'pandas') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"
    r = subprocess.run([sys.executable, "-m", "vpbi_cli.cli", "--help"], capture_output=True,
                       text=True)
    assert r.returncode == 0 and "run" in r.stdout and "report" in r.stdout
