"""One rule turns a transport delay into control samples (``sim.fields.delay_samples``), for the
run configuration, the design plant and the environment alike."""

import pytest

from maglev.gym.options import DomainRandomization, EnvOptions
from maglev.sim.build import design_plant
from maglev.sim.config import RunConfig
from maglev.sim.fields import delay_samples, whole_samples


@pytest.mark.parametrize("rate_hz", [1000.0, 500.0, 250.0])
def test_a_whole_sample_delay_is_its_samples_everywhere(rate_hz):
    for n in (0, 1, 3, 7, 20):
        delay_ms = n * 1e3 / rate_hz
        assert whole_samples(delay_ms * 1e-3, 1 / rate_hz)
        config = RunConfig().with_overrides({"rate_hz": rate_hz, "delay_ms": delay_ms})
        design = design_plant(rate_hz, delay_ms * 1e-3)
        env = EnvOptions(rate_hz=rate_hz, command_delay_ms=delay_ms)
        assert config.delay_samples == design.command_delay_samples == env.command_delay_samples == n


def test_a_bound_that_is_not_whole_samples_keeps_the_periods_within_it():
    assert delay_samples(2.5e-3, 1e-3) == 2  # 2.5 periods: 2 fit (not rounded up to 3)
    assert not whole_samples(2.5e-3, 1e-3)
    assert delay_samples(3e-3 - 1e-15, 1e-3) == 3  # round-off below a whole number is that number
    env = EnvOptions(randomization=DomainRandomization(max_added_delay_ms=2.5))
    assert env.max_added_delay_samples == 2
