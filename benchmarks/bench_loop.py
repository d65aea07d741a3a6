"""The twin's loop: per-tick costs, the servo scenario against bare mj_step, memory, and
the independent solve_ivp simulation as speed baseline and accuracy cross-check.

Run: ``python -m benchmarks.bench_loop`` (or ``python -m benchmarks`` for everything).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
import timeit

import mujoco
import numpy as np

from benchmarks.common import machine, median_seconds
from maglev.sim.build import build_controller, design_plant
from maglev.sim.config import RunConfig
from maglev.sim.runner import prepare, reference_m, run
from maglev.twin.contact import CONTACT_BIT
from maglev.twin.plant import Plant
from maglev.twin.sensor import SensorParams

SERVO = RunConfig(controller="eimc", duration_s=60.0)


def per_tick_costs_us() -> dict[str, float]:
    """Median cost of one call of each block of the loop [µs]."""
    plant = Plant()
    out = {}
    for kind in ("eimc", "piv", "imc"):
        controller = build_controller(RunConfig(controller=kind))
        controller.reset(0.009)
        out[f"{kind}.step"] = _per_call(lambda c=controller: c.step(0.0, 0.009, 0.00901))
    loop = design_plant(1000.0).current_loop()
    out["current_loop.step"] = _per_call(lambda: loop.step(1.3, 1.29))
    out["position_sensor.measure"] = _per_call(lambda: plant.position_sensor.measure(0.009))
    out["current_sensor.measure"] = _per_call(lambda: plant.current_sensor.measure(1.29))
    return out


def _per_call(fn, number: int = 20000) -> float:
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def bare_mj_step_s(steps: int, contacts: bool = True) -> float:
    """The floor: the same model, the same number of physics steps, one mj_step call per tick
    (``contacts=False``: with collision detection off, the contact-free floor)."""
    plant = Plant()
    model, data = plant.model, plant.data
    if not contacts:
        model.opt.disableflags |= CONTACT_BIT

    def go():
        plant.reset_levitating(0.009)
        for _ in range(steps // plant.nstep):
            data.qpos[0], data.qvel[0] = 0.009, 0.0  # stay in free flight, like the controlled ball
            mujoco.mj_step(model, data, plant.nstep)

    return median_seconds(go, repeats=5)


def tick_budget_us(config: RunConfig) -> dict[str, float]:
    """Where one tick of ``config``'s run goes [µs]: physics (the gated steps of the run, replayed),
    controller, current loop, sensors, and the loop's own bookkeeping (the rest)."""
    prepared = prepare(config)
    plant, controller, loop = prepared.plant, prepared.controller, prepared.current_loop
    start = time.perf_counter()
    result = run(prepared, progress=False)
    total = (time.perf_counter() - start) / len(result.trace) * 1e6
    trace = result.trace
    replay = Plant(control_period_s=config.dt)
    model, data = replay.model, replay.data
    gaps, velocities, currents, volts = (trace[c].tolist() for c in ("gap_m", "velocity_m_s", "current_A", "voltage_V"))

    def replay_us(gated: bool, contacts: bool) -> float:
        """The run's physics steps replayed, gated (as the run does) or with contacts fixed on/off."""
        gate = replay.contact_gate.update if gated else lambda *_: None
        if not gated:
            model.opt.disableflags = (model.opt.disableflags & ~CONTACT_BIT) | (0 if contacts else CONTACT_BIT)

        def physics():
            for gap, velocity, current, voltage in zip(gaps, velocities, currents, volts):
                data.qpos[0], data.qvel[0], data.act[0], data.ctrl[0] = gap, velocity, current, voltage
                gate(gap, velocity, current)
                mujoco.mj_step(model, data, replay.nstep)

        return median_seconds(physics, repeats=5) / len(gaps) * 1e6

    floor_us, always_on_us = replay_us(False, contacts=False), replay_us(False, contacts=True)
    physics_us = replay_us(True, contacts=True)
    n = len(gaps)
    refs, meas = trace["ref_m"].tolist(), trace["gap_meas_m"].tolist()
    controller.reset(meas[0])
    step = controller.step
    controller_us = median_seconds(lambda: [step(0.0, r, y) for r, y in zip(refs, meas)], repeats=3) / n * 1e6
    commands, measured = trace["current_cmd_A"].tolist(), trace["current_meas_A"].tolist()
    loop_us = median_seconds(lambda: [loop.step(c, i) for c, i in zip(commands, measured)], repeats=3) / n * 1e6
    position, current_sensor = plant.position_sensor.measure, plant.current_sensor.measure
    sensors_us = (
        median_seconds(lambda: [(position(g), current_sensor(i)) for g, i in zip(gaps, currents)], repeats=3) / n * 1e6
    )
    parts = {"physics": physics_us, "controller": controller_us, "current_loop": loop_us, "sensors": sensors_us}
    return (
        {"total": total}
        | parts
        | {"loop_bookkeeping": total - sum(parts.values())}
        | {"physics_contact_free_floor": floor_us, "physics_contacts_always_on": always_on_us}
    )


def peak_memory_mb(config: RunConfig) -> float:
    """Peak resident memory of a fresh process running one scenario run [MB]."""
    code = (
        "import resource, sys\nfrom maglev.sim.config import RunConfig\nfrom maglev.sim.runner import run\n"
        f"run(RunConfig.model_validate({config.as_dict()!r}), progress=False)\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def independent_comparison(duration_s: float = 10.0) -> dict:
    """PIV on the servo reference, ideal sensor: twin against solve_ivp, time and gap RMS."""
    from tests.support.independent import simulate_independent

    config = RunConfig(controller="piv", ideal_sensor=True, duration_s=duration_s)
    twin_result = run(config, progress=False)
    plant = Plant(sensor=SensorParams(ideal=True))
    controller = build_controller(config)
    loop = design_plant(config.rate_hz).current_loop()
    reference, _ = reference_m(config, plant.params.travel_m)
    import time

    start = time.perf_counter()
    gaps = simulate_independent(controller, loop, reference, 1 / config.rate_hz)
    ivp_wall = time.perf_counter() - start
    twin_gap = twin_result.trace["gap_m"]
    variation = np.sqrt(np.mean(np.square(twin_gap - twin_gap.mean())))
    rms_diff = np.sqrt(np.mean(np.square(twin_gap - gaps)))
    return {
        "duration_s": duration_s,
        "twin_wall_s": twin_result.wall_time_s,
        "solve_ivp_wall_s": ivp_wall,
        "speedup": ivp_wall / twin_result.wall_time_s,
        "gap_rms_difference_mm": rms_diff * 1e3,
        "gap_rms_variation_mm": variation * 1e3,
        "relative_rms_difference": rms_diff / variation,
    }


def main() -> dict:
    print(f"machine: {machine()}, mujoco {mujoco.__version__}")
    ticks = per_tick_costs_us()
    for name, us in ticks.items():
        print(f"  {name:<28}{us:8.2f} µs")
    run(SERVO, progress=False)  # warm-up (imports, linearisation cache)
    walls = [run(SERVO, progress=False).wall_time_s for _ in range(5)]
    wall = float(np.median(walls))
    steps = SERVO.samples * Plant().nstep
    floor = bare_mj_step_s(steps)
    contact_free = bare_mj_step_s(steps, contacts=False)
    ungated = run(SERVO.with_overrides({"contact_gating": False}), progress=False).wall_time_s
    budget = tick_budget_us(SERVO.with_overrides({"duration_s": 20.0}))
    memory = peak_memory_mb(SERVO)
    independent = independent_comparison()
    result = {
        "per_tick_us": ticks,
        "servo_60s": {
            "wall_s": wall,
            "realtime_factor": SERVO.duration_s / wall,
            "bare_mj_step_s": floor,
            "ratio_to_bare": wall / floor,
            "peak_memory_mb": memory,
            "contact_free_mj_step_s": contact_free,
            "ungated_wall_s": ungated,
            "physics_to_contact_free_floor": budget["physics"] / budget["physics_contact_free_floor"],
        },
        "tick_budget_us": budget,
        "independent": independent,
    }
    s = result["servo_60s"]
    print(f"servo 60 s, EIMC: wall {s['wall_s']:.3f} s, real-time factor {s['realtime_factor']:.1f}× (target ≥ 140×)")
    print(f"bare mj_step, same {steps} steps: {floor:.3f} s; twin/bare = {s['ratio_to_bare']:.2f} (target ≤ 2.0)")
    print(
        f"the same run with collision detection always on: {ungated:.3f} s "
        f"({SERVO.duration_s / ungated:.1f}× real time); gated: {wall / ungated:.2f} of it"
    )
    print(
        f"bare mj_step with collision detection off, same steps: {contact_free:.3f} s "
        f"({contact_free / floor:.2f} of it on)"
    )
    print(
        f"the run's physics steps replayed: gated {budget['physics']:.2f} µs a tick, contacts always off "
        f"{budget['physics_contact_free_floor']:.2f} µs, always on {budget['physics_contacts_always_on']:.2f} µs; "
        f"gated/contact-free floor = {s['physics_to_contact_free_floor']:.2f} (target ≤ 1.2)"
    )
    print("per-tick budget [µs]: " + ", ".join(f"{k} {v:.2f}" for k, v in budget.items()))
    print(f"peak memory of one run: {memory:.0f} MB (target ≤ 200 MB)")
    i = independent
    print(
        f"solve_ivp, PIV servo {i['duration_s']:g} s: {i['solve_ivp_wall_s']:.2f} s vs twin {i['twin_wall_s']:.3f} s: "
        f"twin {i['speedup']:.1f}× faster (target ≥ 10×)"
    )
    print(
        f"gap RMS difference {i['gap_rms_difference_mm'] * 1e3:.3f} µm = {i['relative_rms_difference']:.2%} "
        f"of the gap's RMS variation {i['gap_rms_variation_mm']:.3f} mm (target ≤ 2 %)"
    )
    return result


if __name__ == "__main__":
    result = main()
    if "--json" in sys.argv:
        json.dump(result, sys.stdout, indent=2)
