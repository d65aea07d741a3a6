"""Build controllers for the twin: the plant's own linearisation feeds every design."""

from __future__ import annotations

import functools
from dataclasses import dataclass

from controllers.base import DESIGN_GAP_M, sample_period_s
from controllers.current import CurrentLoop, design_current_loop
from controllers.eimc import EIMC, PAPER_K2_THETA_S, PAPER_THETA_S, design_eimc, model_from_linearization
from controllers.imc import ConventionalIMC
from controllers.piv import PIV, design_piv
from twin.linearize import Linearization, linearize
from twin.model import load_model
from twin.plant import Plant

CONTROLLERS = {
    "eimc": "enhanced IMC, K0–K3 (paper section 4)",
    "piv": "PIV + feed-forward, Quanser's design (the paper's baseline [15])",
    "imc": "conventional IMC (paper section 3): unstable on this plant by design",
}


@dataclass(frozen=True)
class ControllerSettings:
    """What a user chooses about a controller (SI units).

    ``design_gap_m`` is the operating point the designs linearise at (eq. 32: 6 mm);
    ``theta_s`` the EIMC/IMC model delay (eq. 32: 1 ms); ``k2_theta_s`` the delay K2's rule
    is evaluated at (eq. 35: 10 ms); ``lambda_s`` the IMC filter's λ; ``k2_gain`` and
    ``k2_tau_s`` replace eqs. (24)–(25)'s K2 when given.
    """

    kind: str = "eimc"
    rate_hz: float = 1000.0
    lambda_s: float = 0.2
    theta_s: float = PAPER_THETA_S
    k2_theta_s: float = PAPER_K2_THETA_S
    design_gap_m: float = DESIGN_GAP_M
    k2_gain: float | None = None
    k2_tau_s: float | None = None

    def __post_init__(self):
        if self.kind not in CONTROLLERS:
            raise ValueError(f"controller = {self.kind!r}: must be one of {sorted(CONTROLLERS)}")
        sample_period_s(self.rate_hz)
        if not (self.lambda_s > 0):
            raise ValueError(f"lambda = {self.lambda_s!r} s: must be > 0 s")


@functools.lru_cache(maxsize=32)
def _nominal_linearization(gap_m: float) -> Linearization:
    # the nominal model's linearisation is the same for every run: compute it once
    return linearize(Plant(model=load_model()), gap_m)


def plant_linearization(plant: Plant, gap_m: float) -> Linearization:
    """The plant's linearisation at ``gap_m`` (cached for the nominal model)."""
    if plant.params == Plant.nominal_params():
        return _nominal_linearization(gap_m)
    return linearize(Plant(model=plant.model), gap_m)


def build_current_loop(plant: Plant, rate_hz: float) -> CurrentLoop:
    return CurrentLoop(design_current_loop(plant.params), sample_period_s(rate_hz), plant.voltage_limit_V)


def build_controller(settings: ControllerSettings, plant: Plant):
    """The position controller ``settings`` describe, designed on ``plant``'s linearisation."""
    dt = sample_period_s(settings.rate_hz)
    gap = settings.design_gap_m
    current = plant.params.equilibrium_current_A(gap)
    if settings.kind == "piv":
        return PIV(design_piv(plant.params, gap), dt)
    model = model_from_linearization(plant_linearization(plant, gap))
    if settings.kind == "imc":
        return ConventionalIMC(**model, theta_s=settings.theta_s, lambda_s=settings.lambda_s, dt=dt,
                               operating_gap_m=gap, operating_current_A=current)
    design = design_eimc(**model, theta_s=settings.theta_s, k2_theta_s=settings.k2_theta_s,
                         lambda_s=settings.lambda_s, k2_gain=settings.k2_gain, k2_tau_s=settings.k2_tau_s)
    return EIMC(design, dt, gap, current)
