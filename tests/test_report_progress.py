"""The report's progress bar: its clock moves within a step and it says what the step is doing."""

import time

from maglev import report


def test_the_bar_shows_the_step_its_sub_count_and_a_moving_clock(capsys, monkeypatch):
    monkeypatch.setattr(report._steps, "REDRAW_S", 0.05)
    with report._steps(True) as step:
        step()
        step.note("3/9 runs · delay MPC, 10 ms added")
        noted = capsys.readouterr().err
        time.sleep(0.3)  # no step ends, no note: only the redraw thread writes now
        written_while_idle = capsys.readouterr().err
    assert f"{report.STEPS[0]} · 3/9 runs · delay MPC, 10 ms added" in noted
    assert written_while_idle.count("report: 0/") >= 3  # redrawn while the step worked


def test_without_a_terminal_nothing_is_drawn(capsys):
    with report._steps(False) as step:
        step()
        step.note("anything")
    assert capsys.readouterr().err == ""
