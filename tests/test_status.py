"""The run's status (``sim.status.RunStatus``) and the plant's own (``twin.PlantStatus``)."""

import pytest

from maglev.sim.status import RunStatus
from maglev.twin import PlantStatus


def test_a_run_is_ok_or_lost_or_neither():
    assert [s for s in RunStatus if s.ok] == [RunStatus.OK]
    assert {s for s in RunStatus if s.lost} == {RunStatus.BALL_DROPPED, RunStatus.HIT_MAGNET, RunStatus.DIVERGED}
    for failed in (RunStatus.CONTROLLER_ERROR, RunStatus.NO_CONTROLLER, RunStatus.ERROR):
        assert not failed.ok and not failed.lost  # the controller (or the run) failed, not the ball


def test_a_status_read_back_from_a_file_is_the_type():
    row = {"status": "hit_magnet"}  # as metrics.json and sweep rows hold it
    assert RunStatus(row["status"]).lost and RunStatus("ok").ok
    assert RunStatus.HIT_MAGNET == "hit_magnet"  # written as its text
    with pytest.raises(ValueError):
        RunStatus("levitating")  # a plant's state, not a run's outcome


def test_a_lost_run_is_named_by_the_plants_state():
    for lost in (s for s in RunStatus if s.lost):
        assert PlantStatus(lost.value).value == lost.value


def test_the_plant_tells_its_state(plant):
    assert plant.status is PlantStatus.RESTING
    plant.reset_levitating(0.009)
    assert plant.status is PlantStatus.LEVITATING
    plant.data.qpos[plant.gap_index] = -1e-4
    assert plant.status is PlantStatus.HIT_MAGNET
    plant.data.qvel[plant.velocity_index] = float("nan")
    assert plant.status is PlantStatus.DIVERGED
