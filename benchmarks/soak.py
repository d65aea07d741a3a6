"""Soak: one simulated hour of levitation under EIMC with sensor noise.

The hour runs as 60 one-minute calls of ``simulate`` that continue the same plant and
controller (so the trace of each minute is freed before the next): resident memory must be
flat, the set-point error must not drift, and the status must stay ``ok``.

Run: ``python -m benchmarks.soak [--minutes N]``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from benchmarks.common import machine
from maglev.sim.build import build_controller, design_plant
from maglev.sim.config import RunConfig
from maglev.sim.loop import simulate
from maglev.sim.runner import reference_m
from maglev.twin.plant import Plant
from maglev.twin.sensor import SensorParams


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def main(minutes: int = 60) -> dict:
    config = RunConfig(controller="eimc", reference="setpoint", setpoint_mm=9.0, duration_s=60.0)
    plant = Plant(sensor=SensorParams(noise_std_m=config.noise_std_mm * 1e-3), seed=config.seed)
    controller = build_controller(config)
    loop = design_plant(config.rate_hz).current_loop()
    plant.reset_on_post()
    loop.reset()
    controller.reset(plant.gap_m)
    first, _ = reference_m(config, plant.params.travel_m)  # the first minute lifts off the post
    steady = np.full(config.samples, config.setpoint_mm * 1e-3)
    rows, start = [], time.perf_counter()
    rss_start = None
    for minute in range(minutes):
        trace, outcome = simulate(plant, controller, loop, first if minute == 0 else steady)
        e_um = (trace["ref_m"] - trace["gap_m"]) * 1e6
        late = trace["time_s"] >= trace["time_s"][0] + (5.0 if minute == 0 else 0.0)
        rows.append(
            {
                "minute": minute + 1,
                "status": outcome.status.value,
                "mean_error_um": float(e_um[late].mean()),
                "rms_error_um": float(np.sqrt(np.mean(e_um[late] ** 2))),
                "rss_mb": rss_mb(),
            }
        )
        if minute == 0:
            rss_start = rows[0]["rss_mb"]
        if not outcome.status.ok:
            break
    wall = time.perf_counter() - start
    result = {
        "machine": machine(),
        "simulated_s": 60.0 * len(rows),
        "wall_s": wall,
        "rss_start_mb": rss_start,
        "rss_end_mb": rows[-1]["rss_mb"],
        "status": rows[-1]["status"],
        "minutes": rows,
    }
    print(f"machine: {result['machine']}")
    print(
        f"{len(rows)} min simulated in {wall:.1f} s ({60 * len(rows) / wall:.0f}× real time); status {result['status']}"
    )
    print(f"RSS after minute 1: {rss_start:.1f} MB, after minute {len(rows)}: {result['rss_end_mb']:.1f} MB")
    for row in rows[:: max(1, len(rows) // 6)] + [rows[-1]]:
        print(
            f"  minute {row['minute']:>3}: mean error {row['mean_error_um']:+7.3f} µm, "
            f"RMS {row['rms_error_um']:6.3f} µm, RSS {row['rss_mb']:.1f} MB"
        )
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--minutes", type=int, default=60)
    main(parser.parse_args().minutes)
