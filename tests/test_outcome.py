"""How a run ended and the exit code of ``groundstation run`` (groundstation/fleet/run/outcome.py);
the flights that end each way are in test_mission_run.py (clean, aborted) and test_run_faults.py
(completed with errors)."""

from __future__ import annotations

from groundstation.fleet.run.outcome import exit_code, outcome


def test_the_outcome_rule() -> None:
    assert outcome(True, []) == "completed" and outcome(True, ["x"]) == "completed_with_errors"
    assert outcome(False, []) == "aborted" == outcome(False, ["x"])
    assert exit_code({"outcome": "completed"}) == 0
    assert exit_code({"completed": True, "errors": ["geofence"]}) == 10
    assert exit_code({"completed": False, "errors": []}) == 11
