"""The measurement chain: the ball-position sensor and current sensing, through a 12-bit ADC.

Position (Quanser's convention): the sensor outputs 0 V with the ball on the post and 4.95 V at
the magnet face, and the control software turns volts into gap with Quanser's K_B = 2.83 mm/V.
A real sensor's own gain K_s and its zero drift from those values; the twin keeps the two
apart, so that a recording can carry a gain error and an offset:

    V      = (u + c·u²)/K_s + n,  u = T_b − x_b − x_o,        n ~ N(0, (σ_x/K_s)²)
    V_meas = q·clip(round(V/q), −2^(bits−1), 2^(bits−1) − 1)
    x_meas = T_b − K_r·V_meas

with K_s the sensor's gain (``sensitivity_m_per_V``), K_r the gain the software reads it with
(``readout_m_per_V``, Quanser's 2.83 mm/V), x_o the offset (``offset_m``) and
q = 2·V_range/2^bits (20/4096 V = 4.88 mV, i.e. 0.0138 mm of gap), and c the sensor's
quadratic term (``quadratic_per_m``, a term of the plant's ladder, 0 by default: a linear
sensor; ``docs/plant.md``).  Without noise, quantisation and quadratic term,
x_meas = T_b − (K_r/K_s)·(T_b − x_b − x_o): a sensor whose gain is the
software's (K_s = K_r) reads x_b + x_o, and the defaults (K_s = K_r, x_o = 0) read x_b.

Current: the ADC reads the voltage across the sense resistor, I_meas = q·round(R_s·I/q)/R_s.

``BatchSensors`` is the same chain over N members' sensors at once (arrays, the same
arithmetic element-wise, each member's own noise stream), for ``twin.batch``.

With ``ideal=True`` both read the true value (no noise, no quantisation, no gain error and no
offset), for verification.  The noise comes from a seeded generator, so the same seed gives
the same noise.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

#: Quanser's K_B: the gain the control software converts the sensor's volts to gap with [m/V].
QUANSER_SENSITIVITY_M_PER_V = 2.83e-3


@dataclass(frozen=True)
class SensorParams:
    """Settings of the measurement chain.

    Attributes
    ----------
    sensitivity_m_per_V : K_s, the position sensor's own gain [m/V] (Quanser's 2.83 mm/V).
    readout_m_per_V : K_r, the gain the control software reads the sensor with [m/V]
        (Quanser's 2.83 mm/V); K_s ≠ K_r is a gain error.
    offset_m : x_o, the sensor's offset, as gap [m]: it reads x_b + x_o when K_s = K_r.
    quadratic_per_m : c, the sensor's quadratic term [1/m]: V = (u + c·u²)/K_s, u = T_b − x_b − x_o.
    noise_std_m : σ of the additive Gaussian position noise, expressed as gap [m].
    adc_bits : ADC resolution.
    adc_range_V : the ADC reads ±adc_range_V.
    ideal : read true values (no noise, no quantisation, no gain error, no offset).
    """

    sensitivity_m_per_V: float = QUANSER_SENSITIVITY_M_PER_V
    readout_m_per_V: float = QUANSER_SENSITIVITY_M_PER_V
    offset_m: float = 0.0
    quadratic_per_m: float = 0.0
    noise_std_m: float = 5e-6
    adc_bits: int = 12
    adc_range_V: float = 10.0
    ideal: bool = False

    def __post_init__(self):
        if not (math.isfinite(self.sensitivity_m_per_V) and self.sensitivity_m_per_V > 0):
            raise ValueError(f"SensorParams.sensitivity_m_per_V = {self.sensitivity_m_per_V!r}: must be > 0")
        if not (math.isfinite(self.readout_m_per_V) and self.readout_m_per_V > 0):
            raise ValueError(f"SensorParams.readout_m_per_V = {self.readout_m_per_V!r}: must be > 0")
        if isinstance(self.offset_m, bool) or not (
            isinstance(self.offset_m, (int, float)) and math.isfinite(self.offset_m)
        ):
            raise ValueError(f"SensorParams.offset_m = {self.offset_m!r}: must be a finite number [m]")
        if not math.isfinite(self.quadratic_per_m):
            raise ValueError(f"SensorParams.quadratic_per_m = {self.quadratic_per_m!r}: must be a finite number [1/m]")
        if not (math.isfinite(self.noise_std_m) and self.noise_std_m >= 0):
            raise ValueError(f"SensorParams.noise_std_m = {self.noise_std_m!r}: must be ≥ 0 m")
        if not (isinstance(self.adc_bits, int) and 2 <= self.adc_bits <= 24):
            raise ValueError(f"SensorParams.adc_bits = {self.adc_bits!r}: must be an integer in [2, 24]")
        if not (math.isfinite(self.adc_range_V) and self.adc_range_V > 0):
            raise ValueError(f"SensorParams.adc_range_V = {self.adc_range_V!r}: must be > 0 V")

    @property
    def lsb_V(self) -> float:
        """One ADC count, 2·V_range/2^bits [V]."""
        return 2 * self.adc_range_V / 2**self.adc_bits

    @property
    def adc_counts(self) -> tuple[int, int]:
        """The ADC's count range, (−2^(bits−1), 2^(bits−1) − 1)."""
        half = 2 ** (self.adc_bits - 1)
        return -half, half - 1

    @property
    def count_m(self) -> float:
        """One ADC count as the gap the software reads, K_r·q [m] (13.8 µm for Quanser's)."""
        return self.readout_m_per_V * self.lsb_V

    def ideal_reading_m(self, gap_m, travel_m: float):
        """x_meas = T_b − (K_r/K_s)·(u + c·u²), u = T_b − x_b − x_o: this sensor's reading without
        noise and ADC [m]."""
        return ideal_reading_m(
            gap_m, self.sensitivity_m_per_V, self.offset_m, travel_m, self.readout_m_per_V, self.quadratic_per_m
        )

    def true_gap_m(self, reading_m, travel_m: float):
        """The gap an ideal reading came from, ``ideal_reading_m``'s inverse [m]."""
        return true_gap_m(
            reading_m, self.sensitivity_m_per_V, self.offset_m, travel_m, self.readout_m_per_V, self.quadratic_per_m
        )

    def gap_range_m(self, travel_m: float) -> tuple[float, float]:
        """The true gaps whose voltage the ADC reads without clipping, x_b = T_b − x_o − K_s·V for
        V in [−2^(bits−1)·q, (2^(bits−1) − 1)·q] [m] (the face and the post lie within, for Quanser's)."""
        v_low, v_high = (count * self.lsb_V for count in self.adc_counts)
        k, base = self.sensitivity_m_per_V, travel_m - self.offset_m
        return base - k * v_high, base - k * v_low


def bent(distance_m, quadratic_per_m):
    """u + c·u²: the sensor's distance from the post through its quadratic term [m] (callers take
    u itself when c = 0, the linear sensor's arithmetic to the bit)."""
    return distance_m + quadratic_per_m * distance_m * distance_m


def ideal_reading_m(
    gap_m, gain_m_per_V: float, offset_m: float, travel_m: float, readout_m_per_V: float, quadratic_per_m: float = 0.0
):
    """x_meas = T_b − (K_r/K_s)·(u + c·u²), u = T_b − x_b − x_o: the position sensor's law without
    noise and ADC (K_s the sensor's gain, K_r the software's, x_o the offset, c the quadratic term;
    arrays or numbers) [m]."""
    if quadratic_per_m:
        return travel_m - (readout_m_per_V / gain_m_per_V) * bent(travel_m - gap_m - offset_m, quadratic_per_m)
    return travel_m - (readout_m_per_V / gain_m_per_V) * (travel_m - gap_m - offset_m)


def true_gap_m(
    reading_m,
    gain_m_per_V: float,
    offset_m: float,
    travel_m: float,
    readout_m_per_V: float,
    quadratic_per_m: float = 0.0,
):
    """x_b = T_b − x_o − u, u the root of u + c·u² = s, s = (K_s/K_r)·(T_b − x_meas), the one
    near s: u = 2s/(1 + √(1 + 4c·s)) (u = s when c = 0): the inverse of ``ideal_reading_m`` [m]."""
    if quadratic_per_m:
        s = (gain_m_per_V / readout_m_per_V) * (travel_m - reading_m)
        return travel_m - offset_m - 2 * s / (1 + np.sqrt(1 + 4 * quadratic_per_m * s))
    return travel_m - offset_m - (gain_m_per_V / readout_m_per_V) * (travel_m - reading_m)


class _Adc:
    """V_meas = q·clip(round(V/q), −2^(bits−1), 2^(bits−1) − 1)."""

    def __init__(self, params: SensorParams):
        self._lsb = params.lsb_V
        self._low, self._high = params.adc_counts

    def __call__(self, volts: float) -> float:
        counts = min(max(round(volts / self._lsb), self._low), self._high)
        return counts * self._lsb


class NoiseStream:
    """n ~ N(0, σ²) [V], one sample a call, from a seeded generator drawn a block at a time (one
    generator call per block, not per sample): ``block`` is the block in hand and ``next`` the
    index of its next sample (``len(block)``: a new block is due).

    The blocks grow from ``FIRST`` to ``BLOCK`` samples (doubling): a short episode does not pay
    for 4 096 draws.  The generator's normals do not depend on how they are blocked (NumPy's
    ``Generator.normal`` draws them one after another), so the stream is the same sequence
    whatever the blocks, and a batch may draw its members' in blocks of its own."""

    FIRST, BLOCK = 64, 4096

    def __init__(self, std_V: float, seed: int = 0):
        self.std_V = std_V
        self.reset(seed)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.block = np.empty(0)
        self.next = 0

    def new_block(self, size: int | None = None) -> np.ndarray:
        """The generator's next ``size`` samples (default: twice the last block, ``FIRST`` to
        ``BLOCK``) as the block in hand (``next`` back at 0)."""
        size = size or min(max(2 * len(self.block), self.FIRST), self.BLOCK)
        self.block = self.rng.normal(0.0, self.std_V, size)
        self.next = 0
        return self.block

    def draw(self) -> float:
        if self.next == len(self.block):
            self.new_block()
        value = self.block[self.next]
        self.next += 1
        return float(value)


class PositionSensor:
    """x_meas = T_b − K_r·ADC((u + c·u²)/K_s + n), u = T_b − x_b − x_o; the true gap when ideal."""

    def __init__(self, params: SensorParams, travel_m: float, seed: int = 0):
        self.params = params
        self.travel_m = travel_m
        self._adc = _Adc(params)
        self.noise = NoiseStream(params.noise_std_m / params.sensitivity_m_per_V, seed)

    def reset(self, seed: int) -> None:
        self.noise.reset(seed)

    def volts(self, gap_m: float) -> float:
        """The sensor's output voltage as the ADC reads it [V]."""
        k = self.params.sensitivity_m_per_V
        if self.params.quadratic_per_m:
            raw = bent(self.travel_m - gap_m - self.params.offset_m, self.params.quadratic_per_m) / k
        else:
            raw = (self.travel_m - gap_m - self.params.offset_m) / k
        if self.noise.std_V > 0:
            raw += self.noise.draw()
        return self._adc(raw)

    def measure(self, gap_m: float) -> float:
        """The measured gap [m]."""
        if self.params.ideal:
            return gap_m
        return self.travel_m - self.params.readout_m_per_V * self.volts(gap_m)


class CurrentSensor:
    """I_meas = ADC(R_s·I)/R_s; the true current when ideal."""

    def __init__(self, params: SensorParams, sense_resistance_ohm: float):
        self.params = params
        self.sense_resistance_ohm = sense_resistance_ohm
        self._adc = _Adc(params)

    def measure(self, current_A: float) -> float:
        if self.params.ideal:
            return current_A
        return self._adc(self.sense_resistance_ohm * current_A) / self.sense_resistance_ohm


class BatchSensors:
    """The position and current chains above over N members (``twin.batch``): each member's
    reading is its own sensors' bit for bit, from their parameters and noise streams."""

    def __init__(self, positions: Sequence[PositionSensor], currents: Sequence[CurrentSensor]):
        self._streams = [p.noise for p in positions]
        params = [p.params for p in positions]
        self.travel_m = np.array([p.travel_m for p in positions])
        self.offset_m = np.array([p.offset_m for p in params])
        self.quadratic_per_m = np.array([p.quadratic_per_m for p in params])
        self._bent = bool(self.quadratic_per_m.any())
        self.sensitivity_m_per_V = np.array([p.sensitivity_m_per_V for p in params])
        self.readout_m_per_V = np.array([p.readout_m_per_V for p in params])
        self.ideal = np.array([p.ideal for p in params])
        self.all_ideal, self.any_ideal = bool(self.ideal.all()), bool(self.ideal.any())
        self.lsb_V = np.array([p.lsb_V for p in params])
        self.low, self.high = (np.array(counts, dtype=float) for counts in zip(*(p.adc_counts for p in params)))
        self.noisy = np.flatnonzero([s.std_V > 0 for s in self._streams])
        self._all_noisy = self.noisy.size == len(positions)
        self.sense_resistance_ohm = np.array([c.sense_resistance_ohm for c in currents])
        self.current_ideal = np.array([c.params.ideal for c in currents])
        self._any_current_ideal = bool(self.current_ideal.any())
        self._block = NoiseStream.BLOCK
        self._noise = np.zeros((len(positions), self._block))
        self._next = np.zeros(len(positions), dtype=int)
        self._rows = np.arange(len(positions))
        self.adopt()

    def adopt(self, which: Iterable[int] | None = None) -> None:
        """Members ``which`` (indices; all by default) go on with their noise streams as they
        stand: the block in hand, and the generator for the next."""
        for i in range(len(self._streams)) if which is None else which:
            stream = self._streams[i]
            if not stream.std_V > 0:  # no noise (as ``noisy`` says)
                self._next[i] = 0
            else:  # what is left of its block, at the end of the member's row (none: a new one is due)
                self._place(i, stream.block[stream.next :])

    def _place(self, i: int, samples: np.ndarray) -> None:
        """Member i's next noise ``samples``, at the end of its row (its next sample the first)."""
        self._next[i] = self._block - samples.size
        self._noise[i, self._next[i] :] = samples

    def _noise_V(self) -> np.ndarray:
        """One noise sample per member, from its own stream: a member whose row is used up takes
        its stream's next block (growing as ``NoiseStream`` grows it: a short episode does not
        draw ``BLOCK`` samples)."""
        due = self._next[self.noisy] == self._block
        if due.any():
            for i in self.noisy[due].tolist():
                self._place(i, self._streams[i].new_block())
        value = self._noise[self._rows, self._next]
        if self._all_noisy:
            self._next += 1
        else:
            self._next[self.noisy] += 1
        return value

    def _adc(self, volts: np.ndarray) -> np.ndarray:
        counts = np.rint(volts / self.lsb_V)
        return np.minimum(np.maximum(counts, self.low), self.high) * self.lsb_V

    def measure_gap_m(self, gap_m: np.ndarray) -> np.ndarray:
        """The measured gaps [m] (the true gap for an ideal sensor, which draws no noise)."""
        if self.all_ideal:
            return gap_m.copy()
        if self._bent:  # the quadratic term (bent); a linear member's c = 0 adds exactly 0 to its u
            raw = bent(self.travel_m - gap_m - self.offset_m, self.quadratic_per_m) / self.sensitivity_m_per_V
        else:
            raw = (self.travel_m - gap_m - self.offset_m) / self.sensitivity_m_per_V
        if self.noisy.size:
            raw = raw + self._noise_V()
        measured = self.travel_m - self.readout_m_per_V * self._adc(raw)
        return np.where(self.ideal, gap_m, measured) if self.any_ideal else measured

    def measure_current_A(self, current_A: np.ndarray) -> np.ndarray:
        r = self.sense_resistance_ohm
        measured = self._adc(r * current_A) / r
        return np.where(self.current_ideal, current_A, measured) if self._any_current_ideal else measured
