import json

import pytest

from maglev import twin
from maglev.twin.linearize import linearize
from tests.support.cli import in_process


@pytest.fixture(scope="module")
def lin6():
    return linearize(twin.Plant(), 0.006)


def test_poles_gain_and_coil_at_6mm(lin6):
    low, high = lin6.ball_poles_rad_s
    assert high == pytest.approx(57.18, rel=1e-2)
    assert low == pytest.approx(-57.18, rel=1e-2)
    assert lin6.gain_m_per_A == pytest.approx(0.0070, rel=1e-2)
    assert lin6.coil_pole_rad_s == pytest.approx(-11 / 0.4125, rel=1e-2)
    assert lin6.equilibrium_current_A == pytest.approx(0.8576, rel=1e-3)


def test_poles_at_9mm():
    low, high = linearize(twin.Plant(), 0.009).ball_poles_rad_s
    assert high == pytest.approx(46.7, rel=1e-2) and low == pytest.approx(-46.7, rel=1e-2)


def test_cli_json_has_the_documented_keys():
    done = in_process("linearize", "--gap-mm", "6", "--json")
    assert done.returncode == 0, done.stderr
    out = done.stdout
    result = json.loads(out)
    keys = {"gap_mm", "equilibrium_current_A", "ball_poles_rad_s", "coil_pole_rad_s", "gain_m_per_A"}
    assert keys <= set(result) and keys <= set(result["analytic"])
    assert len(result["ball_poles_rad_s"]) == 2
    assert all(err < 1e-2 for err in result["relative_error"].values())


def test_cli_rejects_a_gap_outside_the_travel():
    proc = in_process("linearize", "--gap-mm", "20")
    assert proc.returncode == 2 and "--gap-mm '20': must be in (0.5, 14] mm" in proc.stderr  # "must be" once
    assert "must be must be" not in proc.stderr
