"""The reliability campaign script (benchmarks/reliability_campaign.py) runs one trial of
every family against this tree and accounts for each: a tally row per family, every trial
tried or skipped for a reason outside vpbi (never for an error of the script itself).
Slow (real processes, a minute or more): kept out of the default run (pytest -m slow)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "reliability_campaign.py"
FAMILIES = ("kills", "disk", "tamper", "concurrency", "hostile", "environments")


@pytest.mark.slow
def test_one_trial_of_each_family(tmp_path):
    out = tmp_path / "campaign.json"
    r = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--trials", "1", "--seed",
                        "3", "--src", str(ROOT), "--json", str(out)],
                       capture_output=True, text=True, timeout=1200)
    # 0: all clean, 1: vpbi failures found (expected while known bugs remain); 2: no start
    assert r.returncode in (0, 1), r.stdout + r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    data = json.loads(out.read_text())
    assert set(data["tallies"]) == set(FAMILIES) | {"total"}
    for fam in FAMILIES:
        row = data["tallies"][fam]
        assert row["tried"] + row["skipped"] == 1, (fam, row)
        assert row["tried"] == row["clean"] + sum(row[k] for k in (
            "traceback", "hang", "data loss", "foreign deletion", "silent wrong"))
    for trial in data["trials"]:
        assert not (trial["skipped"] or "").startswith("campaign script error"), trial
        assert trial["classification"] in ("clean", "skipped", "traceback", "hang",
                                           "data loss", "foreign deletion", "silent wrong")
    assert (r.returncode == 1) == any(data["tallies"]["total"][k] for k in (
        "traceback", "hang", "data loss", "foreign deletion", "silent wrong"))
    assert "tried" in r.stdout and "silent wrong" in r.stdout  # the tally table
