"""The estimator comparison (analysis/estimator_table.py): each estimator's overrides
choose it, and the table puts both side by side per scenario and case."""

from analysis.estimator_table import ESTIMATORS, KEYS, markdown
from analysis.fault_table import case_config


def test_each_estimator_is_chosen_on_the_fault_case():
    one_euro = case_config("arena", "frames_missing_1s", ESTIMATORS["one_euro"])
    error_state = case_config("arena", "frames_missing_1s", ESTIMATORS["error_state"])
    assert one_euro.velocity_source.error_state_filter is None
    assert error_state.velocity_source.error_state_filter is not None
    assert len(one_euro.faults) == 2 and one_euro.faults[0].start_s == 37.0


def test_the_table_puts_the_estimators_side_by_side():
    rows = [{"scenario": "office", "case": "none", "estimator": e, **{key: 0.0125 for key, _, _ in KEYS}}
            for e in ESTIMATORS]
    rows[0]["max_velocity_error_in_faults_mps"] = None  # no fault window
    rows[1]["velocity_estimate_rmse_mps"] = 0.0101
    lines = markdown(rows).splitlines()
    assert len(lines) == 3 and lines[2].startswith("| office, none | 0.0125 \\| 0.0101 |")
    assert "— \\| 0.013" in lines[2]
