"""`make demo` end to end, on one episode per cell."""

import csv

import pytest
from PIL import Image

from densesumo import demo


@pytest.mark.slow
def test_demo_runs_and_writes_the_report(tmp_path):
    out = tmp_path / "demo"
    assert demo.main(["--episodes", "1", "--out", str(out)]) == 0
    report = (out / "report.md").read_text()
    assert "Table II" in report and "Table III" in report and "PPO (paper)" in report
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    assert len(rows) == 3 * 6 and {r["policy"].split(":")[0] for r in rows} == {"ppo", "mpc", "rule"}
    with Image.open(out / "ppo_merge.gif") as gif:  # an animation of the whole episode, not one frame
        assert gif.n_frames > 10 and gif.size[0] > 400
    # a second demo into the same folder resumes instead of overwriting
    assert demo.main(["--episodes", "1", "--out", str(out)]) == 0
    assert list(csv.DictReader((out / "episodes.csv").open())) == rows
