"""`make demo` end to end, on one episode per cell."""

import pytest

from densesumo import demo


@pytest.mark.slow
def test_demo_runs_and_writes_the_report(tmp_path):
    out = tmp_path / "demo"
    assert demo.main(["--episodes", "1", "--out", str(out)]) == 0
    report = (out / "report.md").read_text()
    assert "Table II" in report and "Table III" in report and "PPO (paper)" in report
    assert (out / "ppo_merge.gif").stat().st_size > 10_000
    # a second demo into the same folder resumes instead of overwriting
    assert demo.main(["--episodes", "1", "--out", str(out)]) == 0
