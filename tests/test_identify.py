"""A controller without linear_system(): its loop identified from impulse responses on the
linearised twin agrees with the analysis of the same law's own linear model."""

import math
import sys
from pathlib import Path

import pytest

from maglev.sim.analysis import analyze
from maglev.sim.config import RunConfig

sys.path.insert(0, str(Path(__file__).parent))


@pytest.mark.parametrize(
    "name, delay_ms",
    [
        ("eimc", 4.0),  # the hardest: the EIMC's own delay model against an added delay
        pytest.param("piv", 0.0, marks=pytest.mark.slow),  # each identification steps 2 × 2¹⁵ samples
        pytest.param("lqr", 0.0, marks=pytest.mark.slow),
    ],
)
def test_identified_margins_match_the_linear_model(name, delay_ms):
    exact = analyze(RunConfig(controller=name, delay_ms=delay_ms))
    found = analyze(RunConfig(controller=f"controllers_for_tests:opaque_{name}", delay_ms=delay_ms))
    assert exact.method == "linear_system" and found.method == "identified"
    assert found.internally_stable and exact.internally_stable
    assert found.delay_margin_ms == pytest.approx(exact.delay_margin_ms, rel=0.02)
    assert found.phase_margin_deg == pytest.approx(exact.phase_margin_deg, abs=0.5)
    assert found.gain_crossover_rad_s == pytest.approx(exact.gain_crossover_rad_s, rel=0.02)
    assert found.gain_margin == pytest.approx(exact.gain_margin, rel=0.02)
    assert found.stability_margin == pytest.approx(exact.stability_margin, rel=0.02)
    assert found.s_yd_peak_db == pytest.approx(exact.s_yd_peak_db, abs=0.2)
    assert found.r_ud_peak_db == pytest.approx(exact.r_ud_peak_db, abs=0.2)
    # the slowest mode: |z| = e^(−σT) from the envelope, against the largest eigenvalue
    assert found.spectral_radius == pytest.approx(exact.spectral_radius, abs=2e-4)


@pytest.mark.slow
def test_a_loop_without_integral_action_has_its_reduction_margin_at_zero_frequency():
    """The MPC's loop gain stays finite at ω = 0 (L(0) real and below −1): its reduction margin
    is there, 1/|L(0)|, off the DFT's grid; identified, it is found at ω = 0 and equals the state
    space's, as do the disk and phase margins."""
    exact = analyze(RunConfig(controller="mpc"))
    found = analyze(RunConfig(controller="controllers_for_tests:opaque_mpc"))
    assert found.method == "identified" and exact.phase_crossover_rad_s == found.phase_crossover_rad_s == 0.0
    assert found.gain_margin == pytest.approx(exact.gain_margin, rel=0.02) and exact.gain_margin < 1
    assert found.stability_margin == pytest.approx(exact.stability_margin, rel=0.02)
    assert found.phase_margin_deg == pytest.approx(exact.phase_margin_deg, abs=0.5)
    assert found.delay_margin_ms == pytest.approx(exact.delay_margin_ms, rel=0.02)


def test_an_unstable_loop_is_identified_as_unstable():
    """30 ms on the command: PIV's loop is unstable (its eigenvalues say so), and so is the
    identified one, without a crash and without a NaN in its summary."""
    exact = analyze(RunConfig(controller="piv", delay_ms=30.0))
    found = analyze(RunConfig(controller="controllers_for_tests:opaque_piv", delay_ms=30.0))
    assert not exact.internally_stable and not found.internally_stable
    assert found.spectral_radius > 1.0
    summary = found.summary()
    assert all(not (isinstance(v, float) and math.isnan(v)) for v in summary.values())


def test_the_delay_scenario_runs_with_any_controller():
    """Its stable flag comes from the identified loop, and agrees with the law's own model."""
    from maglev.scenarios import registry
    from maglev.scenarios.scenario import quick, run_scenario

    delay = quick(registry.get("delay"))
    exact = run_scenario(delay, {"controller": "piv", "duration_s": 2.0}, progress=False)
    found = run_scenario(delay, {"controller": "controllers_for_tests:opaque_piv", "duration_s": 2.0}, progress=False)
    for (_, _, m_exact), (variant, result, m_found) in zip(exact.runs, found.runs):
        assert m_found["stability_method"] == "identified" and m_exact["stability_method"] == "linear_system"
        assert m_found["linear_stable"] == m_exact["linear_stable"], variant.label
        assert result.controller_label == "opaque piv"


def test_the_stability_verdict_identifies_the_loop_once(monkeypatch):
    """``closed_loop_stability`` reads the spectral radius and the verdict of one identification
    (two closed-loop records of 2¹⁵ steps each), not one identification for each."""
    from maglev.sim import analysis, identify

    calls = []

    def counted(*args, **kwargs):
        calls.append(args)
        return real(*args, **kwargs)

    real = identify.identify
    monkeypatch.setattr(identify, "identify", counted)
    result = analysis.closed_loop_stability(RunConfig(controller="controllers_for_tests:opaque_piv"))
    assert len(calls) == 1
    assert result["stability_method"] == "identified" and result["linear_stable"] is True
    assert 0 < result["spectral_radius"] < 1
