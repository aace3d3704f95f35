"""The dry run's calibration on truncated runs (issue 33 item 2): a scenario cut to its
first k steps is those k steps of the whole run, and the calibration solves each cost
class once on a group cut to a few hundred steps, never the whole grid."""

import numpy as np
import pytest

from conftest import MINIMAL_CASE, write
from vpbi_cli.core.solver import solve
from vpbi_cli.run import executor
from vpbi_cli.run.plan import make_plan
from vpbi_cli.run.solve import truncated
from vpbi_cli.study.points import scenario
from vpbi_cli.study.schema import load_case

CASE = MINIMAL_CASE.replace("dt = 0.001\n", "dt = 0.001\napproach_length = 5.0\n") + """
[output]
histories = false
[sweep]
span = [20.0, 30.0]
speed_kmh = [54.0, 90.0]
"""


def _plan(tmp_path):
    return make_plan(load_case(write(tmp_path, CASE)))


def test_a_cut_scenario_is_the_first_steps_of_the_whole_one(tmp_path):
    plan = _plan(tmp_path)
    sc = scenario(plan.study, plan.points, 0)
    cut = truncated(sc, 400)
    assert cut.n_steps == 400 and sc.n_steps > 400
    # the same steps: the peaks of the first 400 steps are those of the whole run's first
    # 400 (the run-up: 5 m at 15 m/s is 333 steps of 1 ms, so the deck is reached)
    full = solve([sc])[0]
    part = solve([cut])[0]
    assert full.ok and part.ok and part.steps == 400
    # a peak reached in the first 400 steps is a peak of the whole run's up to then:
    # never above the whole run's peak
    for name in ("midspan_displacement", "body_acceleration"):
        assert part.stat(name)[0] <= full.stat(name)[0] + 1e-15
    # on the deck from the start: no run-up, the same number of steps
    deck = truncated(sc, -400)
    assert deck.approach_length == 0.0 and deck.n_steps == 400


def test_calibration_times_each_cost_class_on_a_cut_group(tmp_path):
    plan = _plan(tmp_path)
    cal = executor.calibrate(plan)
    # 2 spans x 2 speeds, modes "auto" per span: a class per span (the speeds cost alike)
    assert cal["classes"] == cal["classes_timed"] == len(np.unique(plan.points.modes))
    assert cal["sample_scenarios"] == cal["classes"] * plan.n_scenarios  # groups of 4
    assert cal["estimated_solve_s"] > 0 and cal["steps_per_second"] > 0


@pytest.mark.parametrize("speeds, kernel", [(1, "general"), (8, "lane")])
def test_validate_estimate_knows_the_kernel_and_the_mode_count(tmp_path, speeds, kernel):
    """The model's terms (run/plan.STEP_NS): a lane step costs 5 N (contacts + points) +
    17.1 (DOFs + contacts)^2 ns, so 200 modes against 8 for a quarter car (3 DOFs, 1
    contact, 1 point): (5*400 + 17.1*16) / (5*16 + 17.1*16) = 2273.6 / 353.6 = 6.43 times the
    steps' cost; a general step 17.9 N (contacts + points) + 28.2 (DOFs + contacts)^2:
    (17.9*400 + 28.2*16) / (17.9*16 + 28.2*16) = 7611.2 / 737.6 = 10.32. Eight scenarios
    (speeds) fill a lane group enough for the lanes; one alone runs in the general kernel
    (core/scenario.LANE_MIN_FILL)."""
    from vpbi_cli.run.plan import KERNEL_LOAD_S, SCENARIO_OVERHEAD_S, estimated_solve_s

    def estimate(modes):
        text = MINIMAL_CASE.replace("modes = 4", f"modes = {modes}") + (
            f"[sweep]\nspeed_kmh = {{start = 40, stop = 110, num = {speeds}}}\n"
            if speeds > 1 else "")
        return estimated_solve_s(make_plan(load_case(write(tmp_path, text)), force=True))

    fixed = KERNEL_LOAD_S + SCENARIO_OVERHEAD_S * speeds
    ratio = (estimate(200) - fixed) / (estimate(8) - fixed)
    expected = {"lane": (2000 + 273.6) / (80 + 273.6),
                "general": (7160 + 451.2) / (286.4 + 451.2)}[kernel]
    assert ratio == pytest.approx(expected, rel=1e-9)


def test_a_long_run_says_so_before_it_starts(tmp_path, monkeypatch):
    from conftest import invoke
    from vpbi_cli import cli

    monkeypatch.setattr(cli, "LONG_RUN_S", 0.0)
    text = MINIMAL_CASE + "[output]\nhistories = false\n"
    r = invoke("run", write(tmp_path, text), "--out", tmp_path / "o")
    assert r.exit_code == 0, r.stderr
    assert "note: about" in r.stderr and "--resume finishes it" in r.stderr


def test_the_progress_bar_counts_scenarios_and_the_time_left(capsys):
    """Within the first of 3 batches (a tenth of the run after 5 s): 150 of 1500 scenarios
    and 5 s x 0.9 / 0.1 = 45 s left; at the end, all of them and no time left."""
    import time

    from vpbi_cli import cli

    start = time.monotonic() - 5.0
    cli._progress_bar(0.3, 3, scenarios=1500, start=start)
    assert "150/1,500 scenarios, about 45 s left" in capsys.readouterr().err
    cli._progress_bar(3, 3, scenarios=1500, start=start)
    err = capsys.readouterr().err
    assert "1,500/1,500 scenarios" in err and "left" not in err
