"""Small inputs that went wrong: the resume hint's quoting, --set with a line break, huge
counts in messages, floods of errors, a byte-order mark, a removed manifest, time steps
that cannot resolve a crossing or cannot be counted. Each bad input is exit 2 with a
message naming the file or option, the key, what is wrong and what is allowed."""

from __future__ import annotations

import re
import shlex

import pytest

from conftest import MINIMAL_CASE, invoke, write
from vpbi_cli.fmt import count


def _no_traceback(r):
    assert "Traceback" not in r.stderr and "internal error" not in r.stderr, r.stderr


def _bad_input(r, *words):
    """exit 2, each of words in the message, no traceback."""
    _no_traceback(r)
    assert r.exit_code == 2, r.stderr
    for w in words:
        assert w in r.stderr, (w, r.stderr)


# ------------------------------------------------------------------ the resume hint

def _interrupt_the_run(monkeypatch, after_manifest: bool):
    """run_plan raising KeyboardInterrupt (Ctrl-C) before anything is saved, or after the
    real run_plan has written a manifest with its batches (interrupted at the end)."""
    import vpbi_cli.run.executor as executor

    real = executor.run_plan

    def interrupted(plan, out_dir, *args, **kwargs):
        if after_manifest:
            real(plan, out_dir, *args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(executor, "run_plan", interrupted)


def test_resume_hint_is_shell_quoted_and_finishes_the_run(tmp_path, monkeypatch):
    """Paths with spaces and quotes, a --set value with a space: the printed command,
    split as a shell splits it, is the command that finishes the run."""
    folder = tmp_path / "it's a folder"
    folder.mkdir()
    case = write(folder, MINIMAL_CASE, "my case.toml")
    out = folder / 'out "1"'
    sets = ["study.description=two words"]
    _interrupt_the_run(monkeypatch, after_manifest=False)
    r = invoke("run", case, "--out", out, "--set", sets[0], "-q")
    assert r.exit_code == 130, r.stderr
    assert "no batch is saved yet" in r.stderr and " of ? batches" not in r.stderr
    cmd = r.stderr.split("run it again with: ", 1)[1].strip()
    args = shlex.split(cmd)
    assert args == ["vpbi", "run", str(case), "--set", sets[0], "--out", str(out),
                    "--resume"]
    monkeypatch.undo()
    done = invoke(*args[1:], "-q")
    assert done.exit_code == 0, done.stderr
    assert (out / "summary.parquet").is_file()


def test_resume_hint_counts_the_saved_batches_once_known(tmp_path, monkeypatch):
    case = write(tmp_path, MINIMAL_CASE + "[sweep]\nspan = [20.0, 25.0]\n")
    _interrupt_the_run(monkeypatch, after_manifest=True)
    r = invoke("run", case, "--out", tmp_path / "o", "--batch-size", "1", "-q")
    assert r.exit_code == 130
    assert "2 of 2 batches are saved in" in r.stderr and "--resume" in r.stderr


# ------------------------------------------------------------------ --set

def test_set_with_a_line_break_is_refused(tmp_path):
    """'a=1\\nb = 2' used to set a and drop b silently."""
    p = write(tmp_path, MINIMAL_CASE)
    r = invoke("validate", p, "--set", "vehicle.speed_kmh=50\nbridge.span = 30")
    _bad_input(r, "--set 'vehicle.speed_kmh=50\\nbridge.span = 30'", "line break",
               "allowed: one KEY=VALUE on one line per --set")


# ------------------------------------------------------------------ huge counts

def test_astronomical_step_counts_are_printed_compactly(tmp_path):
    """A speed of 1e-300 km/h: some 10^305 steps, printed as 7.63e+304, not 305 digits
    (and more than any run can count: exit 2 with --force too)."""
    p = write(tmp_path, MINIMAL_CASE)
    r = invoke("validate", p, "--set", "vehicle.speed_kmh=1e-300", "--force")
    _bad_input(r, str(p), "time steps in one scenario", "a higher speed",
               "allowed, with or without --force")
    assert re.search(r"\d[\d,]{25}", r.stderr) is None, r.stderr
    assert re.search(r"\de\+\d{3} time steps", r.stderr), r.stderr


def test_astronomical_grid_sizes_are_printed_compactly(tmp_path):
    """Eight axes of 1000 values: 10^24 points, printed as 1.00e+24."""
    p = write(tmp_path, MINIMAL_CASE + "[sweep]\n" + "".join(
        f'"{k}" = {{ start = 1.0, stop = 2.0, num = 1000 }}\n'
        for k in ("vehicle.body_mass", "vehicle.axle_mass", "vehicle.suspension_stiffness",
                  "vehicle.suspension_damping", "vehicle.tire_stiffness",
                  "pavement.stiffness", "pavement.damping", "bridge.damping_ratio")))
    r = invoke("validate", p)
    _bad_input(r, "1.00e+24 grid points", "allowed without --force: 1,000,000")


def test_count_format():
    assert count(1_336_020) == "1,336,020" and count(2.0e3) == "2,000"
    assert count(10**400) == "1.00e+400" and count(10**5000) == "1.00e+5000"
    assert count(float("inf")) == "inf"


# ------------------------------------------------------------------ the case file

def test_a_flood_of_unknown_tables_lists_the_first_20(tmp_path):
    n = 20_000
    p = write(tmp_path, MINIMAL_CASE + "".join(f"[t{i}]\n" for i in range(n)))
    r = invoke("validate", p)
    _bad_input(r, f"{p}: t0: unknown key; allowed here: study, vehicle",
               f"... and {n - 20:,} more error(s)")
    assert len(r.stderr.splitlines()) == 21


def test_a_byte_order_mark_is_accepted(tmp_path):
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf" + MINIMAL_CASE.encode())
    r = invoke("validate", p)
    assert r.exit_code == 0, r.stderr
    assert "valid. study 'mini'" in r.stdout


# ------------------------------------------------------------------ report

def test_report_of_a_folder_whose_manifest_was_removed_says_so(tmp_path):
    out = tmp_path / "o"
    case = write(tmp_path, MINIMAL_CASE + "[sweep]\nspan = [20.0, 25.0]\n")
    assert invoke("run", case, "--out", out, "-q").exit_code == 0
    (out / "manifest.json").unlink()
    r = invoke("report", out)
    _bad_input(r, f"{out / 'manifest.json'}: missing", "--overwrite")
    assert "no swept axis" not in r.stderr


# ------------------------------------------------------------------ solver.dt

def test_a_step_longer_than_a_tenth_of_the_crossing_is_refused(tmp_path):
    """dt = 1e308 s ran one step with status ok and a DAF of 0. 20 m at 72 km/h: 1 s."""
    p = write(tmp_path, MINIMAL_CASE)
    for dt in ("1e308", "0.2"):
        r = invoke("validate", p, "--set", f"solver.dt={dt}", "--force")
        _bad_input(r, str(p), "solver.dt:", "crosses the 20 m span at 20 m/s",
                   "allowed: dt <= 0.1 s (at least 10 steps per crossing")
    assert invoke("validate", p, "--set", "solver.dt=0.1").exit_code == 0


@pytest.mark.parametrize("dt", ["1e-300", "1e-320"])
def test_a_step_too_short_to_count_is_refused_even_with_force(tmp_path, dt):
    """dt = 1e-300 --force ended in an OverflowError (exit 3); 1e-320 overflowed the
    count itself."""
    p = write(tmp_path, MINIMAL_CASE)
    out = tmp_path / "o"
    r = invoke("run", p, "--out", out, "--set", f"solver.dt={dt}", "--force", "-q")
    _bad_input(r, str(p), "solver.dt = ", "allowed, with or without --force: at most 2^53")
    assert not out.exists()


def test_a_span_beyond_any_bridge_is_refused_with_its_key(tmp_path):
    # span = 1e308 reached the modal model, whose message named no key ("degenerate")
    p = write(tmp_path, MINIMAL_CASE)
    r = invoke("validate", p, "--set", "bridge.span=1e308")
    assert r.exit_code == 2 and "bridge.span" in r.stderr and "5000" in r.stderr
    r = invoke("validate", p, "--set", "bridge.model=continuous", "--set",
               "bridge.spans=[20, 1e9]")
    assert r.exit_code == 2 and "bridge.spans[1]" in r.stderr
