"""Every ``resdob perf`` suite runs in quick mode and returns well-formed figures.

Only the shape of the results is checked here: performance targets live in
the suites themselves and are judged by ``resdob perf``, never by a test.
"""

import json
import math

import pytest

from resdob.app import perf
from resdob.app.cli import main


@pytest.mark.parametrize("name", perf.suite_names())
def test_suite_runs_quick_and_reports_finite_figures(name):
    mod = perf.load(name)
    assert isinstance(mod.DESCRIPTION, str) and mod.DESCRIPTION
    results = mod.run(quick=True)
    assert results, f"suite {name} measured nothing"
    for m in results:
        assert isinstance(m, perf.Measurement)
        assert m.suite == name and m.name and m.unit
        assert math.isfinite(m.median) and m.p10 <= m.median <= m.p90, m
        assert m.repeats >= 1


def test_perf_cli_json_summary_is_the_last_line(capsys, tmp_path):
    out = tmp_path / "perf.json"
    assert main(["perf", "--suite", "dynamics", "--quick", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["suites"] == ["dynamics"] and summary["measurements"]
    assert json.loads(out.read_text()) == summary["measurements"]


def test_measurement_target_direction():
    low = perf.Measurement.from_samples([1.0, 2.0, 3.0], suite="s", name="n", unit="us", target=2.5)
    assert low.median == 2.0 and low.meets_target is True
    high = perf.Measurement.from_samples(
        [1.0, 2.0, 3.0], suite="s", name="n", unit="steps/s", target=2.5, higher_is_better=True
    )
    assert high.meets_target is False
    assert perf.Measurement.from_samples([1.0], suite="s", name="n", unit="us").meets_target is None
