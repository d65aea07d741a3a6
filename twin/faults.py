"""Faults a real rig has, as per-tick schedules the run loop applies.

Every field is optional (None: that fault is absent) and has one value per control tick.
The loop applies them in this order each tick:

    y  ← y + spike[k]                       sensor spikes
    y  ← override[k]  where it is not NaN   sensor reading a fixed value (0 V: the post)
    y  ← y[k−1]       where hold[k]         sensor stuck at its last value
    V  ← V[k−1]       where lost[k]         control sample lost: the DAQ holds the last output
    V  ← clip(V, ±voltage_limit[k])         amplifier limit lowered
    coil sees V − ΔR[k]·I                   coil heating: an extra series resistance ΔR
    M_b ← mass[k]                           a heavier (or lighter) ball from then on

``flags[k]`` is a bitmask of the faults active at tick k (``FLAG_*``), written to the trace.
The coil's extra resistance is applied as the voltage drop ΔR·I at the start of each period,
which keeps the plugin's constants fixed; I changes by under 3 % per 1 ms period, so the
held drop is accurate to that fraction of ΔR·I.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FLAG_SPIKE = 1
FLAG_DROPOUT = 2
FLAG_LOST_SAMPLE = 4
FLAG_VOLTAGE_LIMIT = 8
FLAG_RESISTANCE = 16
FLAG_MASS = 32


@dataclass
class Faults:
    """Per-tick fault schedules (see the module docstring)."""

    spike_m: np.ndarray | None = None
    measurement_override_m: np.ndarray | None = None
    hold_measurement: np.ndarray | None = None
    sample_lost: np.ndarray | None = None
    voltage_limit_V: np.ndarray | None = None
    extra_resistance_ohm: np.ndarray | None = None
    mass_kg: np.ndarray | None = None
    flags: np.ndarray | None = None

    def check_length(self, n: int) -> None:
        for name, value in self.__dict__.items():
            if value is not None and len(value) != n:
                raise ValueError(f"Faults.{name} has {len(value)} samples; the run has {n}")

    def as_lists(self) -> dict:
        """The schedules as Python lists (fast to index in the loop), None where absent."""
        return {
            name: (None if value is None else np.asarray(value).tolist())
            for name, value in self.__dict__.items()
            if name != "flags"
        }
