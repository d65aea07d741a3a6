import json

import pytest

from tests.support.cli import in_process as maglev  # refusals and options: in this process (seconds each faster)


def _design(*args):
    return maglev("design", *args)


def test_eimc_json_has_the_documented_keys_and_eq_35():
    result = json.loads(_design("eimc", "--json").stdout)
    for key, fields in {
        "K0": ("gain", "tau"),
        "K1": ("gain", "tau", "lambda"),
        "K2": ("gain", "tau"),
        "K3": ("gain", "omega", "zeta"),
    }.items():
        assert all(f in result[key] for f in fields)
    assert result["theta_s"] == pytest.approx(0.001)
    assert result["K2"]["gain"] == pytest.approx(-239.92, rel=5e-3)
    assert result["K0"]["tau"] == pytest.approx(0.0175, rel=5e-3)


def test_piv_and_current_json():
    piv = json.loads(_design("piv", "--json").stdout)
    assert {"kp", "ki", "kv", "kff"} <= set(piv)
    assert piv["kp"] == pytest.approx(-194.2, rel=5e-3)
    current = json.loads(_design("current", "--json").stdout)
    assert current["kp"] == pytest.approx(220, rel=5e-3) and current["ki"] == pytest.approx(50430, rel=5e-3)


def test_500hz_design_runs_and_rounds_the_model_delay():
    result = json.loads(_design("eimc", "--rate", "500", "--json").stdout)
    assert result["model_delay_samples"] == 1 and result["dt_s"] == 0.002


def test_out_of_range_k2_delay_is_a_clean_error():
    proc = _design("eimc", "--k2-theta-ms", "30")
    assert proc.returncode == 2
    assert "θ/τ₁" in proc.stderr and "1.5" in proc.stderr and "Traceback" not in proc.stderr


def test_the_header_claims_continuous_gains_only_where_the_discrete_blocks_follow():
    """EIMC's and PIV's rows are continuous gains with their z-domain blocks below; LQR's are
    the discrete-time design's own gains (no continuous form)."""
    for which, continuous in (("eimc", True), ("piv", True), ("lqr", False)):
        lines = _design(which).stdout.splitlines()
        assert lines[0].startswith(f"{which} design at 1000 Hz")
        assert ("continuous gains" in lines[0]) is continuous
        assert any(line.startswith("discrete blocks") for line in lines) is continuous


def test_what_design_says_it_describes_is_what_it_describes():
    """``DESIGNED`` (the help's list and the refusal's) designs, each one; a built-in beyond it
    is refused naming them."""
    from maglev.request import DESIGNED

    for which in DESIGNED:
        assert _design(which, "--json").returncode == 0, which
    assert ", ".join(DESIGNED) in maglev("design", "--help").stdout.replace("\n", " ").replace("  ", " ")
    refused = _design("mpc")
    assert refused.returncode == 2 and f"the built-ins that do: {', '.join(DESIGNED)}" in refused.stderr


def test_the_lqr_gains_are_named_by_the_chains_states_each_in_its_unit():
    """K_x's rows by state (the chain's ``state_labels``), each in A per the state's unit: a
    gain in A/m on the gap, A/(m/s) on the velocity, A/A on the coil current, A/V on the PI
    current loop's integral; on the gap, negative (more current lifts a ball that is too low)."""
    lines = dict(
        line.split(maxsplit=1) for line in _design("lqr").stdout.splitlines()[1:] if line.strip().startswith("K_x")
    )
    units = {name: text.split()[-1] for name, text in lines.items()}
    assert units == {
        "K_x[pi_integral_V]": "A/V",
        "K_x[gap_m]": "A/m",
        "K_x[velocity_m_s]": "A/(m/s)",
        "K_x[current_A]": "A/A",
    }
    assert float(lines["K_x[gap_m]"].split()[0]) < 0
