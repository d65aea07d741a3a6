"""MuJoCo's warnings are captured (``twin.warnings``): counted in the run's result, never
written to ``MUJOCO_LOG.TXT`` in the working directory."""

import json
import subprocess
import sys

import mujoco

from maglev.twin.warnings import MAX_MESSAGES, captured_warnings

FREE_BALL = """
<mujoco><worldbody><body><freejoint/><geom size="0.01" mass="0.068"/></body></worldbody></mujoco>
"""


def _unstable_step() -> None:
    """One step of a fresh free body under a force no float can integrate: MuJoCo warns once."""
    model = mujoco.MjModel.from_xml_string(FREE_BALL)
    data = mujoco.MjData(model)
    data.qfrc_applied[0] = 1e308
    mujoco.mj_step(model, data)


def test_warnings_are_counted_and_the_previous_handler_comes_back(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    outer_seen: list[str] = []
    mujoco.set_mju_user_warning(outer_seen.append)
    try:
        with captured_warnings() as warnings:
            for _ in range(MAX_MESSAGES + 2):
                _unstable_step()  # the same text each time: one message kept
        assert warnings.count == MAX_MESSAGES + 2
        assert warnings.messages == [warnings.first] and "QACC" in warnings.first
        assert outer_seen == []
        _unstable_step()
        assert len(outer_seen) == 1  # the handler that was installed before is back
    finally:
        mujoco.set_mju_user_warning(None)
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_the_handler_comes_back_when_the_block_raises():
    before = mujoco.get_mju_user_warning()
    try:
        with captured_warnings():
            raise RuntimeError("inside")
    except RuntimeError:
        pass
    assert mujoco.get_mju_user_warning() is before


def test_a_run_under_a_huge_force_counts_warnings_and_writes_no_log(tmp_path):
    """issue 24's reproducer: a 1e308 N push makes MuJoCo's acceleration non-finite."""
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    out = tmp_path / "out"
    args = ["run", "regulatory", "--duration", "0.5", "--quiet", "--out", str(out)]
    args += ["--set", "disturbance=force", "--set", "disturbance_start_s=0", "--set", "disturbance_force_N=1e308"]
    proc = subprocess.run([sys.executable, "-m", "maglev", *args], capture_output=True, text=True, cwd=cwd)
    assert proc.returncode == 0, proc.stderr
    assert list(cwd.iterdir()) == []  # no MUJOCO_LOG.TXT, nothing else
    runs = [run for p in out.rglob("metrics.json") for run in json.loads(p.read_text()).get("runs", [])]
    assert runs and all(run["mujoco_warnings"] > 0 and "QACC" in run["mujoco_warning"] for run in runs)
