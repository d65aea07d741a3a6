"""All scenarios, by name."""

from __future__ import annotations

from maglev.scenarios import compare, current_step, delay, imc_unstable, regulatory, servo, step
from maglev.scenarios.scenario import Scenario
from maglev.sim.errors import ConfigError

SCENARIOS: dict[str, Scenario] = {
    m.SCENARIO.name: m.SCENARIO for m in (servo, regulatory, delay, compare, imc_unstable, step, current_step)
}


def get(name: str) -> Scenario:
    key = name.replace("_", "-")
    if key not in SCENARIOS:
        raise ConfigError(f"scenario = {name!r}: must be one of {', '.join(SCENARIOS)}")
    return SCENARIOS[key]
