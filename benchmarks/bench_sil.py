"""Software in the loop on loopback (issue 16): round-trip time, tick jitter and deadline misses
of ``maglev serve`` driven by ``maglev client``, against a bare 1 ms Python loop on the same
machine and the published figure for one on stock Linux.

    period σ   = standard deviation of the interval between successive tick starts [µs]
    lateness   = a tick's start after its due time t_0 + k·T [µs]
    RTT        = observation sent → reply's arrival (kernel stamp) [µs]
    other work = the machine's busy cores during the session, less the twin's and the client's

Run: ``python -m benchmarks.bench_sil [--json]``.
"""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import tempfile
import time
from array import array
from contextlib import contextmanager, nullcontext
from pathlib import Path

import numpy as np

from benchmarks.common import machine
from maglev.scenarios import registry
from maglev.scenarios.scenario import run_scenario
from maglev.sil.scheduling import short_time_slice, timer_slack
from maglev.sil.stats import machine_busy_s, percentiles_us

#: a 1 ms Python loop on stock Linux: σ of its period, about 55 µs (the figure the issue cites)
PUBLISHED_PERIOD_STD_US = 55.0
SESSION = {"controller": "piv", "duration_s": 10.0}


def bare_loop(duration_s: float = 5.0, tuned: bool = False, period_s: float = 1e-3) -> dict:
    """A time-triggered Python loop that does nothing but sleep until each tick is due; ``tuned``:
    with the twin's scheduler requests (1 ns timer slack, 0.1 ms time slice).  ``machine_busy_cores``
    is /proc/stat's, sampled at the kernel's tick: it undercounts short bursts such as this loop's."""
    starts, lateness = array("d"), array("d")
    busy_from, wall_from = machine_busy_s(), time.monotonic()
    with timer_slack() if tuned else nullcontext(), short_time_slice() if tuned else nullcontext():
        origin = time.perf_counter()
        for k in range(1, round(duration_s / period_s) + 1):
            due = origin + k * period_s
            delay = due - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            now = time.perf_counter()
            starts.append(now)
            lateness.append(now - due)
    busy = None if busy_from is None else (machine_busy_s() - busy_from) / (time.monotonic() - wall_from)
    return {
        "ticks": len(starts),
        "period_std_us": float(np.std(np.diff(starts)) * 1e6),
        "lateness_us": percentiles_us(lateness),
        "machine_busy_cores": busy,
    }


def bare_loops(repeats: int = 3, duration_s: float = 2.0) -> dict:
    """``bare_loop`` default and tuned, interleaved ``repeats`` times (the machine's load drifts);
    each figure the median over the repeats."""
    runs = {"default": [], "tuned": []}
    for _ in range(repeats):
        for name in runs:
            runs[name].append(bare_loop(duration_s, tuned=name == "tuned"))
    return {
        name: {
            "period_std_us": float(np.median([r["period_std_us"] for r in rs])),
            "lateness_us": {
                key: float(np.median([r["lateness_us"][key] for r in rs])) for key in ("p50", "p99", "max")
            },
            "machine_busy_cores": float(np.median([r["machine_busy_cores"] or 0.0 for r in rs])),
        }
        for name, rs in runs.items()
    }


@contextmanager
def cpu_hogs(count: int | None = None):
    """``count`` (default: one per core) processes that spin at 100 % while inside: a
    reproducible neighbour for the wake-up latency of a sleeping thread."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count or os.cpu_count())]
    try:
        time.sleep(0.5)  # running, and their slices in steady state
        yield
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def session(pace: str = "realtime", settings: dict = SESSION) -> dict:
    """``maglev serve servo`` and ``maglev client`` as two processes on loopback: the server's
    metrics.json, the client's processor time and the cores other work kept busy."""
    port = str(_free_port())
    options = ["--controller", settings["controller"], "--duration", str(settings["duration_s"])]
    with tempfile.TemporaryDirectory() as directory:
        out = Path(directory) / "run"
        server = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "maglev",
                "serve",
                "servo",
                *options,
                "--pace",
                pace,
                "--port",
                port,
                "--timeout",
                "60",
                "--out",
                str(out),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        client = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "maglev",
                "client",
                "--controller",
                settings["controller"],
                "--port",
                port,
                "--timeout",
                "60",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            _, server_err = server.communicate(timeout=300)
            client_out, _ = client.communicate(timeout=60)
        finally:
            for proc in (server, client):
                if proc.poll() is None:
                    proc.kill()
                    proc.communicate()
        if server.returncode != 0:
            raise RuntimeError(f"maglev serve failed: {server_err}")
        metrics = json.loads((out / "metrics.json").read_text())
    sil = metrics["sil"]
    client_cpu_s = float(re.search(r"\(([\d.]+) s of CPU\)", client_out).group(1))
    others = None
    if sil["machine_busy_cores"] is not None:
        others = sil["machine_busy_cores"] - (sil["twin_cpu_s"] + client_cpu_s) / metrics["wall_time_s"]
    return {
        "sil": sil,
        "wall_time_s": metrics["wall_time_s"],
        "status": metrics["status"],
        "tracking_rms_error_mm": metrics["metrics"]["tracking_rms_error_mm"],
        "client_cpu_s": client_cpu_s,
        "other_work_cores": others,
    }


def main() -> dict:
    print(f"machine: {machine()}")
    result = {"bare_loop": bare_loops()}
    with cpu_hogs():
        result["bare_loop_hogs"] = bare_loops()
    print(
        f"a bare 1 ms Python loop (median of 3 × 2 s; published for stock Linux: period σ ≈ "
        f"{PUBLISHED_PERIOD_STD_US:g} µs)"
    )
    for key, where in (("bare_loop", "as the machine is"), ("bare_loop_hogs", "a spinning process a core")):
        for name, b in result[key].items():
            late, label = b["lateness_us"], f"{where}, {name}"
            print(
                f"  {label:<36} period σ {b['period_std_us']:6.1f} µs; lateness p50 {late['p50']:5.0f} "
                f"p99 {late['p99']:6.0f} max {late['max']:6.0f} µs; machine busy "
                f"{b['machine_busy_cores']:.2f} cores"
            )
    in_process = run_scenario(registry.get("servo"), SESSION, progress=False).runs[0][2]["tracking_rms_error_mm"]
    result["in_process_rms_mm"] = in_process
    for pace in ("realtime", "none"):
        s = result[f"sil_{pace}"] = session(pace)
        sil, rtt = s["sil"], s["sil"]["rtt_us"]
        print(
            f"SIL, pace {pace}: {sil['ticks']} ticks in {s['wall_time_s']:.2f} s, {sil['deadline_misses']} deadline "
            f"misses ({100 * sil['deadline_miss_fraction']:.2f} %); RTT p50 {rtt['p50']:.0f} p99 {rtt['p99']:.0f} "
            f"max {rtt['max']:.0f} µs; twin {sil['twin_cpu_s']:.2f} s CPU, client {s['client_cpu_s']:.2f} s; other "
            f"work {max(s['other_work_cores'], 0.0):.2f} cores"
        )
        if "jitter_us" in sil:
            j = sil["jitter_us"]
            print(
                f"  tick jitter: period σ {j['period_std']:.1f} µs; lateness p50 {j['lateness_p50']:.0f} "
                f"p99 {j['lateness_p99']:.0f} max {j['lateness_max']:.0f} µs; {sil['overruns']} overruns"
            )
        print(
            f"  tracking RMS {s['tracking_rms_error_mm'] * 1e3:.3f} µm against {in_process * 1e3:.3f} µm "
            f"in-process ({100 * (s['tracking_rms_error_mm'] / in_process - 1):+.2f} %)"
        )
    return result


if __name__ == "__main__":
    result = main()
    if "--json" in sys.argv:
        json.dump(result, sys.stdout, indent=2)
