"""What calibrate can fit: the constants, their units and model values, the sensor's equation.

The constants are ``twin.quantities``' fittable rows: the plant's (K_m, R_c, L_c, M) are
written into the model by ``twin.load_model``; the sensor's (K_s, x_o) act on the simulated
gap by the sensor's own law (``twin.sensor.ideal_reading_m``, without noise and ADC):

    x̂_meas = T_b − (K_r/K_s)·(u + c·u²),   u = T_b − x_b − x_o   (c = 0: the linear sensor)

K_r = 2.83 mm/V is the gain the rig's software reads the sensor with, T_b the gap with the
ball on the post (from ``twin.sensor`` and the model).  ``Constants`` holds a full set in
``QUANTITIES`` units; ``nominal_constants`` is the model's, with Quanser's sensor.

The ladder's terms (``twin.quantities``' rows with ``ladder``: the force law's gap offset and
exponent, K_m's saturation, the gap-dependent inductance, the coil's drift, the sensor's
quadratic term) are fittable too, each off at the model's value: ``LADDER_NAMES``.  They, the
offset and its drift are fitted as they are (``LINEAR``: they may be zero or of either sign);
the other constants, positive, by their logarithm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from maglev.sim.fields import nominal_params
from maglev.twin.quantities import quantity, select
from maglev.twin.sensor import SensorParams, true_gap_m
from maglev.twin.sensor import ideal_reading_m as measured_gap_m

#: Every constant ``calibrate`` can fit: its unit (the name carries it too) and what it is.
#: The names are those of ``calibrated.toml`` and of the run configuration: ``twin.quantities``'
#: fittable rows, and the loop's transport delay.
QUANTITIES = {q.name: (q.unit, q.description) for q in select(fittable=True)} | {
    "delay_ms": ("ms", "transport delay on the current command"),
}
#: Constants of the plugin and the ball: written into the model by ``twin.load_model``.
PLANT_NAMES = tuple(q.name for q in select(fittable=True, in_model=True))
#: Constants of the sensor: applied to the simulated gap.
SENSOR_NAMES = tuple(q.name for q in select(fittable=True, in_model=False))
#: The ladder's fittable terms, each off at the model's value (``twin.quantities``).
LADDER_NAMES = tuple(q.name for q in select(fittable=True, ladder=True))
#: A linear drift of the sensor's offset [mm/s] about the fitted part's mean time: fitted when
#: asked for, and the column of ``uncertainty.drift_test``'s score test; not a constant of the
#: twin (the run configuration has no drift).
DRIFT_NAME = "sensor_offset_drift_mm_per_s"
#: The names fitted as they are, not by their logarithm (zero or either sign allowed).
LINEAR = frozenset({"sensor_offset_mm", DRIFT_NAME, *LADDER_NAMES})

__all__ = [
    "QUANTITIES",
    "PLANT_NAMES",
    "SENSOR_NAMES",
    "LADDER_NAMES",
    "LINEAR",
    "DRIFT_NAME",
    "Constants",
    "measured_gap_m",
    "nominal_constants",
    "true_gap_m",
]


@dataclass(frozen=True)
class Constants:
    """Every constant the fit can touch, in ``QUANTITIES`` units (``delay_ms`` apart): one field
    per fittable row of ``twin.quantities`` (``tests/test_quantities.py`` checks that)."""

    km: float
    coil_resistance_ohm: float
    inductance_H: float
    mass_kg: float
    sensor_gain_mm_per_V: float
    sensor_offset_mm: float
    force_gap_offset_mm: float = 0.0
    force_exponent: float = 2.0
    km_saturation_per_A2: float = 0.0
    inductance_gap_H: float = 0.0
    coil_resistance_drift_ohm_per_s: float = 0.0
    sensor_quadratic_per_mm: float = 0.0

    def __post_init__(self):
        for name in PLANT_NAMES + SENSOR_NAMES:
            value = getattr(self, name)
            positive = name not in LINEAR
            if not (isinstance(value, (int, float)) and math.isfinite(value) and (value > 0 or not positive)):
                rule = "a finite number > 0" if positive else "a finite number"
                raise ValueError(f"{name} = {value!r} {QUANTITIES[name][0]}: must be {rule}")

    def plant(self) -> dict[str, float]:
        """``twin.load_model`` keywords (the ladder's terms only where they are on)."""
        return {
            name: float(getattr(self, name))
            for name in PLANT_NAMES
            if name not in LADDER_NAMES or getattr(self, name) != quantity(name).nominal
        }

    def ladder(self) -> dict[str, float]:
        """The ladder's terms that are on (not at the model's value)."""
        return {name: value for name in LADDER_NAMES if (value := float(getattr(self, name))) != quantity(name).nominal}

    def as_dict(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in PLANT_NAMES + SENSOR_NAMES}

    def replace(self, **values: float) -> Constants:
        return Constants(**(self.as_dict() | values))

    @property
    def readout_ratio(self) -> float:
        """K_r/K_s, the measured gap's change per metre of true gap."""
        return SensorParams().readout_m_per_V / (self.sensor_gain_mm_per_V * 1e-3)

    def sensor(self) -> SensorParams:
        """The position sensor these constants describe (Quanser's read-out gain K_r)."""
        return SensorParams(
            sensitivity_m_per_V=self.sensor_gain_mm_per_V * 1e-3,
            offset_m=self.sensor_offset_mm * 1e-3,
            quadratic_per_m=self.sensor_quadratic_per_mm * 1e3,
        )

    def measured_gap_m(self, gap_m):
        """The sensor's ideal reading of ``gap_m`` (``twin.sensor``), about the model's T_b."""
        return self.sensor().ideal_reading_m(gap_m, nominal_params().travel_m)

    def true_gap_m(self, gap_meas_m):
        """Its inverse: the gap an ideal reading came from, about the model's T_b."""
        return self.sensor().true_gap_m(gap_meas_m, nominal_params().travel_m)


def nominal_constants() -> Constants:
    """The model's constants and Quanser's sensor (K_s = 2.83 mm/V, no offset)."""
    return Constants(**{q.name: q.nominal for q in select(fittable=True)})
