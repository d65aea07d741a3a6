"""The report's claims as declared objects: tolerances derived from the sensor and the design,
verdicts that follow from the numbers (on hand-made data, no simulation)."""

from types import SimpleNamespace

import pytest

from maglev.report import claims
from maglev.scenarios.scenario import Variant
from maglev.sim.config import RunConfig

ALL = claims.PAPER_CLAIMS + claims.SPEC_CLAIMS


def test_one_adc_count_is_the_sensor_gain_times_one_count_of_the_12_bit_adc():
    """K_B = 2.83 mm/V (Quanser) times 20 V/2¹² (a 12-bit ±10 V input)."""
    assert claims.ADC_COUNT.value == pytest.approx(2.83 * 20 / 4096, rel=1e-12)
    assert claims.ADC_COUNT.unit == "mm" and "12" in claims.ADC_COUNT.derivation


def test_the_grid_tolerance_is_the_spacing_of_eq_17s_frequency_grid():
    """4 000 log-spaced points from 0.01 rad/s to (just below) Nyquist at 1 kHz."""
    expected = (3141.59 * 0.999 / 0.01) ** (1 / 3999) - 1
    assert claims._grid_resolution().value == pytest.approx(100 * expected, rel=1e-4)


@pytest.mark.parametrize("claim", ALL, ids=lambda c: f"{c.section}:{c.judge.__name__}")
def test_every_claim_declares_its_section_measurement_and_judge(claim):
    assert claim.section and len(claim.measured) > 40 and callable(claim.judge)


def _servo_data(transient_mm: float, p2p_mm: float) -> dict:
    run_result = SimpleNamespace(config=RunConfig())
    metrics = {"max_transient_error_mm": transient_mm, "tracking_p2p_error_mm": p2p_mm}
    return {
        "scenarios": {"servo": SimpleNamespace(runs=[(Variant("run"), run_result, metrics)])},
        "servo_prediction_mm": 1.0,
    }


@pytest.mark.parametrize(
    "counts, verdict",
    [((0.5, 0.5), "reproduced"), ((0.5, 1.5), "partly"), ((1.5, 1.5), "not reproduced")],
)
def test_the_servo_claim_allows_one_adc_count_above_the_papers_numbers(counts, verdict):
    count = claims.ADC_COUNT_MM
    data = _servo_data(0.014 + counts[0] * count, 0.004 + counts[1] * count)
    row = claims.assess(claims.SERVO, data)
    assert row["verdict"] == verdict
    assert row["tolerances"] == [claims.ADC_COUNT.summary()]
    assert "λ = 0.2 s" in row["twin"]  # from the run's configuration, the EIMC's default λ


def _k2_data(rule_cost: float, optimum_cost: float) -> dict:
    def k2(cost):
        return {
            "hinf_cost": cost,
            "kc_A_per_m": -240.0,
            "tau_s": 0.02,
            "delay_margin_ms": 10.0,
            "regulatory_peak_deviation_mm": 0.5,
        }

    return {"k2": {"rule": k2(rule_cost), "optimum": k2(optimum_cost)}}


def test_the_k2_rule_solves_eq_17_only_within_the_grid_resolution_of_the_optimum():
    step = claims._grid_resolution().value / 100
    assert claims.assess(claims.K2, _k2_data(1.0 + step / 2, 1.0))["verdict"] == "reproduced"
    assert claims.assess(claims.K2, _k2_data(1.0 + 2 * step, 1.0))["verdict"] == "not reproduced"


def _step_run(label: str, status: str = "ok", **metrics):
    from maglev.sim.status import RunStatus

    config = RunConfig(reference="square", setpoint_mm=6.0, square_amplitude_mm=1.0)
    outcome = SimpleNamespace(status=RunStatus(status))
    return (Variant(label), SimpleNamespace(config=config, outcome=outcome, voltage_limit_V=24.0), metrics)


def test_the_step_table_has_a_row_per_controller_with_both_directions():
    from maglev.report.render import step_table

    runs = [
        _step_run(
            "MPC",
            up_overshoot_pct=7.25,
            up_settling_time_s=0.14,
            down_overshoot_pct=0.54,
            down_settling_time_s=0.1075,
            peak_current_A=1.33,
            voltage_saturated=True,
        ),
        _step_run(
            "EIMC",
            up_overshoot_pct=0.4,
            up_settling_time_s=None,
            down_overshoot_pct=0.4,
            down_settling_time_s=0.738,
            peak_current_A=1.046,
            voltage_saturated=False,
        ),
        _step_run("LOST", status="hit_magnet"),
    ]
    lines = step_table(SimpleNamespace(runs=runs))
    text = "\n".join(lines)
    assert "±1 mm about 6 mm" in text and "±24 V rail" in text
    assert "| MPC | 7.2 % | 0.140 s | 0.5 % | 0.107 s | 1.330 A | yes |" in lines
    assert "| EIMC | 0.4 % | not recovered | 0.4 % | 0.738 s | 1.046 A | no |" in lines
    assert "| LOST | hit_magnet | — | — | — | — | — |" in lines
