"""Linear analysis of the implemented loop: poles, margins, sensitivities, eq. (17)'s H∞ cost.

Everything is computed on the twin's own linearisation at the operating gap and on the
discrete controller exactly as implemented (``controllers.linear``), with python-control.

- Closed-loop poles: the eigenvalues of the whole interconnection (controller, added delay,
  current loop, coil and ball); internally stable when all lie inside the unit circle.
- Margins of the loop broken at the plant input (the current command): L = −C_yu·P, with P
  the current command → gap chain and C_yu the controller's gap → command channel.  The
  plant is open-loop unstable, so the gain margin is a *reduction* margin (< 1): the loop
  goes unstable if its gain drops below gm.  The delay margin is pm/ω_gc.
- Sensitivities (eqs. 15–16), for a current d added at the plant input: S_yd = y/d [m/A] and
  R_ud = u/d (the controller's whole command; for the EIMC with a perfect model eq. 16's u₂
  is its K2 part).
- Eq. (17)'s cost, J = sup_ω ‖(W1·S_yd, W2·R_ud)‖₂, with the weights that encode the paper's
  6 dB bound: W1 = 1/(2·K_b) A/m (|S_yd| may reach twice the plant's static gain K_b) and
  W2 = 1/2 (|R_ud| may reach 2).  J ≤ 1 means both bounds hold at every frequency.  The
  supremum is taken on 4 000 log-spaced frequencies from 0.01 rad/s to Nyquist.
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

import control
import numpy as np

from maglev.controllers.base import NoLinearModel, PositionController, measures_current
from maglev.controllers.current import CurrentLoop
from maglev.controllers.linear import BadLinearModel, controller_system
from maglev.controllers.watchdog import ControllerTimeout, overrun_message
from maglev.sim.build import build_controller, run_design_plant
from maglev.sim.config import RunConfig
from maglev.sim.errors import ConfigError, in_users_code, where
from maglev.sim.fields import GapMM, checked
from maglev.sim.identify import SAMPLES
from maglev.sim.linear import closed_loop, spectral_radius
from maglev.sim.registry import BUILTIN
from maglev.sim.runner import finite_or_none

if TYPE_CHECKING:
    from maglev.sim.identify import IdentifiedLoop
    from maglev.twin.linearize import Linearization

SIX_DB = 2.0  # 6 dB, as a ratio


@dataclass
class Analysis:
    """The linear analysis of one configuration (SI units, frequencies in rad/s)."""

    controller: str
    gap_mm: float
    poles: np.ndarray = field(repr=False)
    internally_stable: bool
    spectral_radius: float
    gain_margin: float
    phase_margin_deg: float
    gain_crossover_rad_s: float
    phase_crossover_rad_s: float
    delay_margin_ms: float
    stability_margin: float
    s_yd_peak_m_per_A: float
    s_yd_peak_db: float  # relative to the plant's static gain K_b
    r_ud_peak: float
    r_ud_peak_db: float
    hinf_cost: float
    method: str  # "linear_system" (the controller's own) or "identified" (sim.identify)
    omega_rad_s: np.ndarray = field(repr=False)
    loop: np.ndarray = field(repr=False)
    s_yd: np.ndarray = field(repr=False)
    r_ud: np.ndarray = field(repr=False)

    def summary(self) -> dict:
        """The scalar results, JSON-ready (None where undefined)."""
        out = {}
        for key, value in asdict(self).items():
            if isinstance(value, np.ndarray) or key.startswith("_"):
                continue
            if isinstance(value, float) and not math.isfinite(value):
                value = None
            out[key] = value
        out["closed_loop_poles"] = [[float(p.real), float(p.imag)] for p in self.poles]
        out["six_db_bound"] = (  # of an unstable loop: no steady response to hold to a bound
            {"S_yd": self.s_yd_peak_db <= 6.0, "R_ud": self.r_ud_peak_db <= 6.0} if self.internally_stable else None
        )
        out["weights"] = {"W1_A_per_m": 1 / (SIX_DB * self._kb), "W2": 1 / SIX_DB}
        return out

    _kb: float = field(default=math.nan, repr=False)


def frequency_grid(dt: float) -> np.ndarray:
    return np.logspace(-2, np.log10(math.pi / dt * 0.999), 4000)


def frequency_response(system, omega: np.ndarray) -> np.ndarray:
    """H(e^{jωT}) = C·(zI − A)⁻¹·B + D of a SISO discrete system, one batched solve for every ω."""
    ss = control.ss(system)
    A, B, C, D = (np.asarray(m, dtype=float) for m in (ss.A, ss.B, ss.C, ss.D))
    z = np.exp(1j * omega * ss.dt)
    if A.shape[0] == 0:
        return np.full(z.shape, D[0, 0], dtype=complex)
    resolvent = z[:, None, None] * np.eye(A.shape[0]) - A
    x = np.linalg.solve(resolvent, np.broadcast_to(B.astype(complex), (z.size,) + B.shape))
    return (C @ x)[:, 0, 0] + D[0, 0]


def hinf_cost(s_yd: np.ndarray, r_ud: np.ndarray, kb: float) -> float:
    """J = sup ‖(W1·S_yd, W2·R_ud)‖₂ with W1 = 1/(2·K_b), W2 = 1/2 (eq. 17's weights, module doc)."""
    return float(np.max(np.hypot(np.abs(s_yd) / (SIX_DB * kb), np.abs(r_ud) / SIX_DB)))


_MARGINS = (
    "gain_margin",
    "phase_margin_deg",
    "stability_margin",
    "phase_crossover_rad_s",
    "gain_crossover_rad_s",
    "delay_margin_s",
)


#: |L| at a gain crossover python-control reports may be off 1 by this much: more is a spurious root
CROSSOVER_TOLERANCE = 1e-3


def sampled_margins(loop: np.ndarray, omega: np.ndarray) -> dict[str, float]:
    """Gain, phase, stability and delay margins of L read off its frequency response ``loop`` on
    the ascending grid ``omega`` [rad/s] (0 included where L(0) is finite), crossings found by
    linear interpolation between neighbouring points.

    A phase crossover is where Im L changes sign with Re L < 0 (or ω = 0 with L(0) real and
    negative: a loop without integral action on an open-loop unstable plant crosses there); its
    gain margin is 1/|L| there, and the one nearest 1 (in dB) is reported, as python-control's
    ``stability_margins`` reports it (< 1: a reduction margin).  A gain crossover is where |L|
    passes 1; the smallest phase margin 180° + ∠L is reported, its delay margin pm/ω_gc.  The
    stability (disk) margin is min |1 + L| over the grid.
    """
    loop, omega = np.asarray(loop, dtype=complex), np.asarray(omega, dtype=float)
    gains: list[tuple[float, float]] = []  # (margin, ω)
    if omega[0] == 0 and loop[0].real < 0 and abs(loop[0].imag) <= 1e-12 * abs(loop[0]):
        gains.append((1 / abs(loop[0]), 0.0))
    im = loop.imag
    for k in np.flatnonzero(np.sign(im[:-1]) * np.sign(im[1:]) < 0):
        f = im[k] / (im[k] - im[k + 1])
        crossing = loop[k] + f * (loop[k + 1] - loop[k])
        if crossing.real < 0:
            gains.append((1 / abs(crossing.real), omega[k] + f * (omega[k + 1] - omega[k])))
    phases: list[tuple[float, float]] = []  # (margin [deg], ω)
    log_mag = np.log(np.abs(loop))
    for k in np.flatnonzero(np.sign(log_mag[:-1]) * np.sign(log_mag[1:]) < 0):
        f = log_mag[k] / (log_mag[k] - log_mag[k + 1])
        crossing = loop[k] + f * (loop[k + 1] - loop[k])
        margin = (math.degrees(np.angle(crossing)) + 360.0) % 360.0 - 180.0  # 180° + ∠L, in (−180°, 180°]
        phases.append((margin, omega[k] + f * (omega[k + 1] - omega[k])))
    gm, wpc = min(gains, key=lambda g: abs(math.log(g[0]))) if gains else (math.inf, math.nan)
    pm, wgc = min(phases, key=lambda p: abs(p[0])) if phases else (math.inf, math.nan)
    ok = math.isfinite(pm) and math.isfinite(wgc) and wgc > 0
    return {
        "gain_margin": float(gm),
        "phase_margin_deg": float(pm),
        "stability_margin": float(np.min(np.abs(1 + loop))),
        "phase_crossover_rad_s": float(wpc),
        "gain_crossover_rad_s": float(wgc),
        "delay_margin_s": math.radians(pm) / wgc if ok else math.nan,
    }


def loop_margins(loop) -> dict[str, float]:
    """Gain, phase, stability and delay margins of a loop transfer L (negative feedback).

    python-control's ``stability_margins``; the delay margin is pm [rad]/ω_gc, the extra
    delay that turns the phase margin to zero at the gain crossover.  Its crossovers of a
    state-space L come from the roots of a polynomial, which for a high-order, badly scaled
    loop can be spurious: a gain crossover where |L| is not 1 (within ``CROSSOVER_TOLERANCE``)
    sends the margins to L's frequency response on ``frequency_grid`` instead.
    """
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # python-control's note on its 'frd' fallback
        gm, pm, sm, wpc, wgc, _ = control.stability_margins(loop)
        spurious = (
            isinstance(loop, control.StateSpace)
            and math.isfinite(wgc)
            and wgc > 0
            and abs(abs(frequency_response(loop, np.array([wgc]))[0]) - 1) > CROSSOVER_TOLERANCE
        )
        if spurious:
            omega = np.concatenate([[0.0], frequency_grid(loop.dt)])
            return sampled_margins(frequency_response(loop, omega), omega)
    ok = math.isfinite(pm) and math.isfinite(wgc) and wgc > 0
    return {
        "gain_margin": float(gm),
        "phase_margin_deg": float(pm),
        "stability_margin": float(sm),
        "phase_crossover_rad_s": float(wpc),
        "gain_crossover_rad_s": float(wgc),
        "delay_margin_s": math.radians(pm) / wgc if ok else math.nan,
    }


@dataclass(frozen=True)
class LinearLoop:
    """``config``'s loop, linearised: the controller as implemented (designed on the nominal
    model), the current loop, the twin's linearisation at the gap, and the interconnection
    (None for a controller without ``linear_system()``: see ``sim.identify``)."""

    config: RunConfig
    gap_mm: float
    controller: PositionController
    current_loop: CurrentLoop
    lin: Linearization
    chain: control.StateSpace
    system: control.StateSpace | None

    @functools.cached_property
    def stability(self) -> tuple[float, bool]:
        """(spectral radius, stable): from the interconnection's eigenvalues, or from the loop
        identified once (``identified``) for a controller without ``linear_system()``."""
        if self.system is None:
            found = self.identified
            return found.spectral_radius, found.stable
        radius = spectral_radius(self.system)
        return radius, radius < 1.0

    @property
    def spectral_radius(self) -> float:
        return self.stability[0]

    @property
    def stable(self) -> bool:
        return self.stability[1]

    @property
    def method(self) -> str:
        return "linear_system" if self.system is not None else "identified"

    def linear_system(self) -> control.StateSpace:
        """The interconnection (``system``); NoLinearModel for a controller without ``linear_system()``."""
        if self.system is None:
            raise NoLinearModel(f"{type(self.controller).__name__} has no linear_system()")
        return self.system

    @functools.cached_property
    def identified(self) -> IdentifiedLoop:
        """The loop identified from the controller's impulse response on the linearised twin
        (``sim.identify``; computed once per loop: it steps the controller 2 × 2¹⁵ times)."""
        key = _identification_key(self.config, self.gap_mm)
        found = None if _BUDGET.memo is None else _BUDGET.memo.get(key)
        if found is None:
            found = self._identify()
            if _BUDGET.memo is not None:
                _BUDGET.memo[key] = found
        return found

    def _identify(self) -> IdentifiedLoop:
        from maglev.sim.failure import NotACommand
        from maglev.sim.identify import identify

        gap, limit = self.gap_mm * 1e-3, self.config.controller_time_limit_s
        what = f"controller {self.config.controller!r}: its step, identified at {self.gap_mm:g} mm,"
        plant = run_design_plant(self.config)
        chain = plant.chain(gap, outputs=("gap_m", "current_A", "voltage_V"))
        operating_voltage_V = plant.chain_limits(gap).operating_voltage_V
        try:
            with in_users_code(what):
                return identify(
                    self.controller,
                    chain,
                    gap,
                    self.lin.equilibrium_current_A,
                    samples=_BUDGET.samples,
                    time_limit_s=limit,
                    voltage_V=operating_voltage_V,
                )
        except ControllerTimeout:
            raise ConfigError(f"{what} {overrun_message(limit)}") from None
        except NotACommand as error:
            raise ConfigError(f"{what} {error}") from None
        except ConfigError:
            raise
        except Exception as error:  # a user's step is the outermost frame of what it raised
            if self.config.controller in BUILTIN:
                raise
            raise ConfigError(f"{what} failed ({where(error)})") from error


@dataclass
class _Budget:
    """How loops are identified: the record's length, and the loops already identified (None:
    none kept) by ``_identification_key``."""

    samples: int
    memo: dict[tuple, IdentifiedLoop] | None = None


_BUDGET = _Budget(samples=SAMPLES)


def _identification_key(config: RunConfig, gap_mm: float) -> tuple:
    """What an identified loop depends on: the controller and its parameters, the rate, the
    added delay, the gap and the step's time limit (not the run's duration, reference or plant)."""
    params = json.dumps(config.controller_params, sort_keys=True, default=repr)
    return (config.controller, params, config.rate_hz, config.delay_ms, gap_mm, config.controller_time_limit_s)


@contextlib.contextmanager
def identifications(samples: int | None = None) -> Iterator[None]:
    """Within it, each loop without ``linear_system()`` is identified once (the report asks for
    the same loop in the delay test, the analysis and the delay search), on ``samples`` samples
    (default ``sim.identify.SAMPLES``; fewer resolve fewer slow modes: ``maglev report --quick``)."""
    saved = (_BUDGET.samples, _BUDGET.memo)
    _BUDGET.samples, _BUDGET.memo = samples or SAMPLES, {}
    try:
        yield
    finally:
        _BUDGET.samples, _BUDGET.memo = saved


def linear_loop(config: RunConfig, gap_mm: float | None = None) -> LinearLoop:
    """The linear closed loop of ``config`` at ``gap_mm`` (default: the set-point)."""
    gap_mm = config.setpoint_mm if gap_mm is None else checked(GapMM, gap_mm, "gap_mm")
    plant = run_design_plant(config)
    controller = build_controller(config, plant)
    current_loop = plant.current_loop()
    lin = plant.linearization(gap_mm * 1e-3)
    # a controller that measures the current reads the chain's current too (sim.linear.closed_loop)
    outputs = ("gap_m", "current_A") if measures_current(controller) else ("gap_m",)
    chain = plant.chain(gap_mm * 1e-3, outputs=outputs)
    try:
        with in_users_code(f"controller {config.controller!r}: its linear_system()"):
            law = controller_system(controller)
    except NoLinearModel:
        law = None
    except BadLinearModel as error:
        raise ConfigError(f"controller {config.controller!r}: {error}") from error
    except ConfigError:
        raise
    except Exception as error:  # a user's linear_system() is the outermost frame of what it raised
        if config.controller in BUILTIN:
            raise
        raise ConfigError(f"controller {config.controller!r}: its linear_system() failed ({where(error)})") from error
    system = None if law is None else closed_loop(law, chain)
    return LinearLoop(config, gap_mm, controller, current_loop, lin, chain, system)


def _peak(response: np.ndarray) -> float:
    """sup |H| on the grid; inf for a response that is not finite (an unstable identified loop)."""
    magnitude = np.abs(response)
    return float(np.max(magnitude)) if np.all(np.isfinite(magnitude)) else math.inf


def closed_loop_stability(config: RunConfig, gap_mm: float | None = None) -> dict:
    """Whether ``config``'s linearised loop is stable, its spectral radius, and how it was found."""
    linear = linear_loop(config, gap_mm)
    radius, stable = linear.stability
    return {
        "linear_stable": stable,
        "spectral_radius": finite_or_none(radius),
        "stability_method": linear.method,
    }


def analyze(config: RunConfig, gap_mm: float | None = None) -> Analysis:
    """Analyse ``config``'s controller on the nominal twin linearised at ``gap_mm``
    (default: the set-point): from its ``linear_system()``, or identified (``sim.identify``)."""
    linear = linear_loop(config, gap_mm)
    controller, lin, system = linear.controller, linear.lin, linear.system
    kb = lin.gain_m_per_A
    if system is None:
        found = linear.identified
        loop_data, omega, s_yd, r_ud = found.loop_frd(), found.omega_rad_s, found.s_yd, found.r_ud
        poles, radius, stable, loop = np.array([]), found.spectral_radius, found.stable, found.loop
    else:
        poles = np.linalg.eigvals(np.asarray(system.A))
        radius = float(np.max(np.abs(poles)))
        stable = radius < 1.0
        loop_data = -(controller_system(controller)[0, 1:] * linear.chain)
        omega = frequency_grid(controller.dt)
        s_yd, r_ud = frequency_response(system[0, 1], omega), frequency_response(system[1, 1], omega)
        loop = frequency_response(loop_data, omega)
    if not stable:  # a margin is a stable loop's distance from instability: an unstable loop has none
        margins = dict.fromkeys(_MARGINS, math.nan)
    elif system is not None:
        margins = loop_margins(loop_data)
    else:  # the identified loop's response, L(0) first where it is finite
        at_dc = found.loop_at_dc
        head = ([at_dc], [0.0]) if np.isfinite(at_dc) else ([], [])
        margins = sampled_margins(np.concatenate([head[0], found.loop]), np.concatenate([head[1], omega]))
    analysis = Analysis(
        controller=config.controller_label,
        gap_mm=linear.gap_mm,
        poles=poles,
        internally_stable=stable,
        spectral_radius=radius,
        gain_margin=margins["gain_margin"],
        phase_margin_deg=margins["phase_margin_deg"],
        gain_crossover_rad_s=margins["gain_crossover_rad_s"],
        phase_crossover_rad_s=margins["phase_crossover_rad_s"],
        delay_margin_ms=margins["delay_margin_s"] * 1e3,
        stability_margin=margins["stability_margin"],
        s_yd_peak_m_per_A=_peak(s_yd),
        s_yd_peak_db=20 * math.log10(_peak(s_yd) / kb),
        r_ud_peak=_peak(r_ud),
        r_ud_peak_db=20 * math.log10(_peak(r_ud)),
        hinf_cost=hinf_cost(s_yd, r_ud, kb),
        omega_rad_s=omega,
        loop=loop,
        s_yd=s_yd,
        r_ud=r_ud,
        method=linear.method,
    )
    analysis._kb = kb
    return analysis


def _margin_lines(a: Analysis) -> list[str]:
    reduction = a.gain_margin < 1
    return [
        f"  gain margin ({'reduction' if reduction else 'increase'}){' ' * (3 if reduction else 4)} "
        f"{a.gain_margin:.3f} ({20 * np.log10(a.gain_margin):.1f} dB) at {a.phase_crossover_rad_s:.1f} rad/s",
        f"  phase margin               {a.phase_margin_deg:.1f}° at {a.gain_crossover_rad_s:.1f} rad/s",
        f"  delay margin               {a.delay_margin_ms:.2f} ms",
        f"  disk (stability) margin    {a.stability_margin:.3f}",
    ]


def _against_bound(a: Analysis, peak_db: float) -> str:
    """A peak against eq. (15)/(16)'s 6 dB bound; of an unstable loop, a response it never settles to."""
    if not a.internally_stable:
        return "(the loop is unstable: not a response it settles to)"
    return f"{'within' if peak_db <= 6 else 'ABOVE'} the 6 dB bound"


def format_analysis(a: Analysis, config: RunConfig, retuned: dict | None = None) -> str:
    """``analyze``'s result as the text ``maglev analyze`` prints (units on every number)."""
    lines = [
        f"{a.controller} on the twin linearised at {a.gap_mm:g} mm, {config.rate_hz:g} Hz, "
        f"{config.delay_ms:g} ms added delay",
        f"  internally stable          {'yes' if a.internally_stable else 'NO'} (spectral radius "
        + (
            f"{a.spectral_radius:.5f}, {len(a.poles)} closed-loop poles)"
            if len(a.poles)
            else f"{a.spectral_radius:.5f}, from the impulse response's decay: no pole list)"
        ),
        *(
            _margin_lines(a)
            if a.internally_stable
            else ["  margins                    none: the closed loop is unstable (a margin is a stable loop's)"]
        ),
        f"  peak |S_yd|/K_b (eq. 15)   {a.s_yd_peak_db:.1f} dB ({a.s_yd_peak_m_per_A * 1e3:.2f} mm/A)  "
        + _against_bound(a, a.s_yd_peak_db),
        f"  peak |R_ud| (eq. 16)       {a.r_ud_peak_db:.1f} dB ({a.r_ud_peak:.2f} A/A)  "
        + _against_bound(a, a.r_ud_peak_db),
        f"  H∞ cost of eq. (17)        {a.hinf_cost:.3f} (W1 = 1/(2·K_b), W2 = 1/2; ≤ 1 meets both bounds)",
    ]
    if len(a.poles):
        slow = sorted(np.log(a.poles.astype(complex)) * config.rate_hz, key=lambda p: -p.real)[:6]
        lines.append(
            "  slowest closed-loop poles  " + ", ".join(f"{p.real:.1f}{p.imag:+.1f}j" for p in slow) + " rad/s"
        )
    if retuned:
        r = retuned
        lines.append(
            f"  re-tuned for stability     K_c = {r['kc_A_per_m']:.1f} A/m, τ_c = {r['tau_s'] * 1e3:.2f} ms, "
            f"λ = {r['lambda_s']:.3f} s: spectral radius {r['spectral_radius']:.5f} "
            f"({'stable' if r['stable'] else 'still unstable'}; from {r['start_spectral_radius']:.5f})"
        )
    return "\n".join(lines)
