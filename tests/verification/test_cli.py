"""``resdob verify``: the report it writes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from resdob.app.cli import main


def test_verify_dob_bound_fails_on_the_running_system_unless_narrowed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # the default γ does not cover the observer's error under the paper's disturbances: not covered, exit 1
    code = main(["verify", "dob-bound", "--robot", "point", "--no-sweep", "--out", str(tmp_path), "--json"])
    assert code == 1
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert not summary["passed"] and summary["exit_code"] == 1
    audit = json.loads((tmp_path / "report.json").read_text())["checks"][1]
    assert not audit["passed"] and audit["result"].startswith("NOT COVERED")
    m = audit["details"]["measured"]
    assert m["max ‖d̂ − d‖"] > m["filter γ"] and m["max ‖d̂ − d‖"] <= m["derived γ"]
    # narrowing the claim to the declared class: reported, not failed
    code = main(
        [
            "verify",
            "dob-bound",
            "--robot",
            "point",
            "--no-sweep",
            "--claim",
            "declared",
            "--out",
            str(tmp_path),
            "--json",
        ]
    )
    assert code == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["passed"] and summary["command"] == "verify"
    rep = json.loads((tmp_path / "report.json").read_text())
    assert "NOT COVERED" in rep["checks"][1]["result"]
    names = [c["name"] for c in rep["checks"]]
    assert names == ["point observer", "point plant: declared class vs measured"]
    check = rep["checks"][0]
    assert check["check"] == "dob-bound" and check["passed"]
    for key in ("assumptions", "result", "solver", "certificate_degree", "time_s", "details"):
        assert key in check
    rows = check["details"]["table"]
    assert {"worst ‖e‖", "γ(T)", "ratio"} <= set(rows[0])
    assert all(0 < r["ratio"] <= 1 for r in rows)
    md = (tmp_path / "report.md").read_text()
    assert "| check | name |" in md and "γ(T)" in md


def test_verify_dob_bound_passes_the_audit_with_the_derived_gamma(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--safety-dob-gamma`` set to the Point's derived class γ: the filter's γ covers the running system."""
    args = ["verify", "dob-bound", "--robot", "point", "--no-sweep", "--out", str(tmp_path), "--json"]
    assert main([*args, "--safety-dob-gamma", "31.7"]) == 0
    audit = json.loads((tmp_path / "report.json").read_text())["checks"][1]
    assert audit["passed"] and not audit["result"].startswith("NOT COVERED")
    m = audit["details"]["measured"]
    assert m["filter γ"] == pytest.approx(31.7) and m["max ‖d̂ − d‖"] <= 31.7
    capsys.readouterr()
    assert main([*args, "--safety-dob-gamma", "-1"]) == 2  # rejected, not run


def test_verify_rejects_bad_arguments() -> None:
    with pytest.raises(SystemExit) as exc:
        main(["verify", "everything"])
    assert exc.value.code == 2
    assert main(["verify", "invariance", "--robot", "car", "--examples", "0", "--out", "/tmp/x"]) == 2


def test_verify_invariance_saves_and_replays_a_case(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["verify", "invariance", "--robot", "car", "--examples", "3", "--out", str(tmp_path), "--json"])
    assert code == 0
    cases = sorted((tmp_path / "cases").glob("*.json"))
    assert cases, "the nominal-filter exit must be saved as a case"
    capsys.readouterr()
    assert main(["verify", "invariance", "--replay", str(cases[0]), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["exited"] and summary["robot"] == "car"


def test_verify_checks_the_safety_options_given_as_on_train(tmp_path: Path) -> None:
    options = ["--safety-dob-theta", "4.0", "--safety-dob-l-t", "1.5"]
    code = main(
        [
            "verify",
            "dob-bound",
            "--robot",
            "point",
            "--no-sweep",
            "--claim",
            "declared",
            "--out",
            str(tmp_path),
            *options,
        ]
    )
    assert code == 0
    rep = json.loads((tmp_path / "report.json").read_text())
    assert "l_t = 1.5" in rep["meta"]["settings"] and "θ = 4.0" in rep["meta"]["settings"]
    assert main(["verify", "dob-bound", "--out", str(tmp_path), "--safety-dob-theta", "-1"]) == 2


def test_verify_audits_the_lag_aware_per_row_claim_as_configured(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """With the actuators' lag in the model and per-row bounds, the audit checks each row's error against
    its γ_i: the Point's measured rows ×1.25 pass; a speed-row bound below the measured error fails."""
    args = ["verify", "dob-bound", "--robot", "point", "--no-sweep", "--out", str(tmp_path), "--json"]
    lag = ["--safety-dob-input-lag-s", "0.05", "0.2", "--safety-dob-gamma", "4.7"]
    assert main([*args, *lag, "--safety-dob-row-gamma", "0.02", "0.02", "0.83", "4.6"]) == 0
    audit = json.loads((tmp_path / "report.json").read_text())["checks"][1]
    assert audit["passed"] and "per-row bounds hold on every row" in audit["result"]
    m = audit["details"]["measured"]
    assert m["max |d̂ − d| row 3"] <= 4.6 and m["max |d̂ − d| row 2"] <= 0.83
    assert m["max ‖d̂ − d‖"] < 0.2 * m["derived γ"]  # the lag takes out the jump the held-input class must cover
    assert any("ū with ū the command through the modelled lag" in a for a in audit["assumptions"])
    capsys.readouterr()
    assert main([*args, *lag, "--safety-dob-row-gamma", "0.02", "0.02", "0.83", "1.0"]) == 1
    audit = json.loads((tmp_path / "report.json").read_text())["checks"][1]
    assert not audit["passed"] and "row 3" in audit["result"] and "> 1" in audit["result"]
    capsys.readouterr()
    assert main([*args, *lag, "--safety-dob-row-gamma", "0.1", "0.1"]) == 2  # one bound per estimated row


def test_verify_with_the_measured_class_audits_each_robot_against_its_own_rows(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from resdob.methods import MEASURED_CLASSES

    args = ["verify", "dob-bound", "--robot", "point", "--robot", "f110", "--no-sweep", "--out", str(tmp_path)]
    assert main([*args, "--safety-disturbance-class", "measured", "--json"]) == 0
    audits = [c for c in json.loads((tmp_path / "report.json").read_text())["checks"] if "plant" in c["name"]]
    assert len(audits) == 2
    for audit, robot in zip(audits, ("point", "f110")):
        m = audit["details"]["measured"]
        assert audit["passed"] and m["filter γ"] == pytest.approx(MEASURED_CLASSES[robot].gamma)
        for row, bound in zip((0, 1, 2, 3), MEASURED_CLASSES[robot].row_gamma):
            assert m[f"max |d̂ − d| row {row}"] <= bound
