"""What calibrate can fit: the constants, their units and model values, the sensor's equation.

The plant's constants (K_m, R_c, L_c, M) are written into the model by ``twin.load_model``;
the sensor's (K_s, x_o) act on the simulated gap, as ``twin.sensor`` states them without
noise and ADC:

    x̂_meas = T_b − (K_r/K_s)·(T_b − x_b − x_o),   x_b = T_b − x_o − (K_s/K_r)·(T_b − x̂_meas)

K_r = 2.83 mm/V is the gain the rig's software reads the sensor with, T_b the gap with the
ball on the post (from ``twin.sensor`` and the model).  ``Constants`` holds a full set in
``QUANTITIES`` units; ``nominal_constants`` is the model's, with Quanser's sensor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from maglev.sim.fields import nominal_params
from maglev.twin.sensor import SensorParams

#: Every constant ``calibrate`` can fit: its unit (the name carries it too) and what it is.
#: The names are those of ``calibrated.toml`` and of the run configuration.
QUANTITIES = {
    "km": ("N·m²/A²", "force constant K_m"),
    "coil_resistance_ohm": ("Ω", "coil resistance R_c"),
    "inductance_H": ("H", "coil inductance L_c"),
    "mass_kg": ("kg", "ball mass M_b"),
    "sensor_gain_mm_per_V": ("mm/V", "position sensor's gain K_s"),
    "sensor_offset_mm": ("mm", "position sensor's offset x_o"),
    "delay_ms": ("ms", "transport delay on the current command"),
}
#: Constants of the plugin and the ball: written into the model by ``twin.load_model``.
PLANT_NAMES = ("km", "coil_resistance_ohm", "inductance_H", "mass_kg")
#: Constants of the sensor: applied to the simulated gap.
SENSOR_NAMES = ("sensor_gain_mm_per_V", "sensor_offset_mm")


def measured_gap_m(gap_m, gain_m_per_V: float, offset_m: float, travel_m: float, readout_m_per_V: float):
    """x_meas = T_b − (K_r/K_s)·(T_b − x_b − x_o): ``twin.sensor`` without noise and ADC."""
    return travel_m - (readout_m_per_V / gain_m_per_V) * (travel_m - gap_m - offset_m)


def true_gap_m(gap_meas_m, gain_m_per_V: float, offset_m: float, travel_m: float, readout_m_per_V: float):
    """x_b = T_b − x_o − (K_s/K_r)·(T_b − x_meas): the inverse of ``measured_gap_m``."""
    return travel_m - offset_m - (gain_m_per_V / readout_m_per_V) * (travel_m - gap_meas_m)


@dataclass(frozen=True)
class Constants:
    """Every constant the fit can touch, in ``QUANTITIES`` units (``delay_ms`` apart)."""

    km: float
    coil_resistance_ohm: float
    inductance_H: float
    mass_kg: float
    sensor_gain_mm_per_V: float
    sensor_offset_mm: float

    def __post_init__(self):
        for name in ("km", "coil_resistance_ohm", "inductance_H", "mass_kg", "sensor_gain_mm_per_V"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} = {value!r} {QUANTITIES[name][0]}: must be a finite number > 0")
        if not math.isfinite(self.sensor_offset_mm):
            raise ValueError(f"sensor_offset_mm = {self.sensor_offset_mm!r} mm: must be a finite number")

    def plant(self) -> dict[str, float]:
        """``twin.load_model`` keywords."""
        return {name: float(getattr(self, name)) for name in PLANT_NAMES}

    def as_dict(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in PLANT_NAMES + SENSOR_NAMES}

    def replace(self, **values: float) -> Constants:
        return Constants(**(self.as_dict() | values))

    @property
    def readout_ratio(self) -> float:
        """K_r/K_s, the measured gap's change per metre of true gap."""
        return SensorParams().readout_m_per_V / (self.sensor_gain_mm_per_V * 1e-3)

    def measured_gap_m(self, gap_m):
        """``measured_gap_m`` with this sensor, about the model's T_b."""
        return measured_gap_m(
            gap_m,
            self.sensor_gain_mm_per_V * 1e-3,
            self.sensor_offset_mm * 1e-3,
            nominal_params().travel_m,
            SensorParams().readout_m_per_V,
        )

    def true_gap_m(self, gap_meas_m):
        """``true_gap_m`` with this sensor, about the model's T_b."""
        return true_gap_m(
            gap_meas_m,
            self.sensor_gain_mm_per_V * 1e-3,
            self.sensor_offset_mm * 1e-3,
            nominal_params().travel_m,
            SensorParams().readout_m_per_V,
        )


def nominal_constants() -> Constants:
    """The model's constants and Quanser's sensor (K_s = 2.83 mm/V, no offset)."""
    params, sensor = nominal_params(), SensorParams()
    return Constants(
        km=params.km,
        coil_resistance_ohm=params.coil_resistance_ohm,
        inductance_H=params.inductance_H,
        mass_kg=params.mass_kg,
        sensor_gain_mm_per_V=sensor.sensitivity_m_per_V * 1e3,
        sensor_offset_mm=sensor.offset_m * 1e3,
    )
