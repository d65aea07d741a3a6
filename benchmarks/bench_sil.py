"""Software in the loop on loopback: what a lab needs to trust the real-time link.

One command measures, for the C example (``examples/sil-c``) and ``maglev client``, at 1 kHz and
500 Hz, as the machine is and with a spinning process on every core (``--hogs``):

    deadline misses   = ticks without a reply by their deadline (0.9·T after the send) / ticks
    RTT               = observation sent → reply's arrival (kernel stamp), p50 / p99 / max, the late
                        replies included (a reply that never came is a miss, not a round trip); the
                        quickest late reply's (above the budget: a reply in time is never late)
    lateness          = a tick's start after its due time t_0 + k·T, p50 / p99 / max
    jitter            = σ of the interval between successive tick starts
    idle              = lock-step, a client that takes 1 ms a reply: the twin's processor time over
                        the run's wall time (a waiting twin sleeps: it must be a small fraction)
    machine busy      = every process's processor time over the wall time, and of it the time a
                        virtual machine's host ran something else (steal): the load it was under
    bare loop         = the machine's own floor: a Python loop that only sleeps until each 1 ms tick
                        is due, with the twin's scheduler requests (its lateness, its σ)

and prints (``--out FILE``: also writes) one Markdown table, with the machine and its load
average (``uptime``'s) before and after, so that a run on an idle machine can be told from one
on a busy one.

Run: ``python -m benchmarks.bench_sil [--duration 60] [--rates 1000,500] [--out FILE] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from array import array
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from benchmarks.common import machine
from maglev.sil.scheduling import short_time_slice, timer_slack
from maglev.sil.stats import machine_cores, machine_times_s, percentiles_us

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE_C = ROOT / "examples" / "sil-c"
MAGLEV = [sys.executable, "-m", "maglev"]
#: the think time of the idle session's client [s]
THINK_S = 1e-3


@contextmanager
def cpu_hogs(count: int | None = None):
    """``count`` (default: one per core) processes that spin at 100 % while inside."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count or os.cpu_count() or 1)]
    try:
        time.sleep(0.5)  # running, and their slices in steady state
        yield
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()


def bare_loop(duration_s: float, period_s: float = 1e-3) -> dict:
    """A time-triggered Python loop that does nothing but sleep until each tick is due, with the
    twin's scheduler requests (1 ns timer slack, 0.1 ms time slice): a ``row`` of its own."""
    starts, lateness = array("d"), array("d")
    machine_from, wall_from = machine_times_s(), time.monotonic()
    with timer_slack(), short_time_slice():
        origin = time.monotonic()
        for k in range(1, round(duration_s / period_s) + 1):
            due = origin + k * period_s
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            now = time.monotonic()
            starts.append(now)
            lateness.append(now - due)
    wall_s = time.monotonic() - wall_from
    late = percentiles_us(lateness)
    return {
        "session": f"bare {period_s * 1e3:g} ms Python loop (sleep until due), the machine's floor",
        "ticks": len(starts),
        "misses": None,
        "miss_percent": None,
        "rtt_us": [None] * 3,
        "late_rtt_min_us": None,
        "lateness_us": [late["p50"], late["p99"], late["max"]],
        "period_std_us": float(np.std(np.diff(starts)) * 1e6),
        "overruns": None,
        "kernel_drops": None,
        "twin_cpu_percent": None,
        **machine_cores(machine_from, wall_s),
        "status": None,
    }


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def build_c_client(directory: Path) -> Path:
    """examples/sil-c built with its Makefile in ``directory``; the binary."""
    shutil.copytree(EXAMPLE_C, directory, dirs_exist_ok=True, ignore=shutil.ignore_patterns("piv_client", "*.json"))
    subprocess.run(["make", "-s", "-C", str(directory)], check=True)
    return directory / "piv_client"


def design_constants(directory: Path, rate_hz: float) -> Path:
    """``maglev design piv --rate HZ --json``, written where the C client reads it."""
    path = directory / f"piv-{rate_hz:g}.json"
    if not path.exists():
        out = subprocess.run(
            [*MAGLEV, "design", "piv", "--rate", f"{rate_hz:g}", "--json"], check=True, capture_output=True
        )
        path.write_bytes(out.stdout)
    return path


def session(client: list[str], rate_hz: float, duration_s: float, pace: str = "realtime") -> dict:
    """``maglev serve servo`` (PIV's settings, ``rate_hz``) driven by ``client`` (its arguments after
    the port); the server's metrics.json."""
    port = str(_free_port())
    with tempfile.TemporaryDirectory() as directory:
        out = Path(directory) / "run"
        server = subprocess.Popen(
            [
                *MAGLEV,
                "serve",
                "servo",
                "--controller",
                "piv",
                "--rate",
                f"{rate_hz:g}",
                "--duration",
                f"{duration_s:g}",
            ]
            + ["--pace", pace, "--port", port, "--timeout", "60", "--out", str(out)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        remote = subprocess.Popen(
            [arg.replace("{port}", port) for arg in client], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        try:
            _, server_err = server.communicate(timeout=duration_s * 3 + 120)
            _, client_err = remote.communicate(timeout=60)
        finally:
            for proc in (server, remote):
                if proc.poll() is None:
                    proc.kill()
                    proc.communicate()
        if server.returncode != 0 or remote.returncode != 0:
            raise RuntimeError(f"the session failed: {server_err} {client_err}")
        return json.loads((out / "metrics.json").read_text())


def clients(build: Path, rate_hz: float) -> dict[str, list[str]]:
    """The two clients' command lines for ``rate_hz`` ({port}: the twin's)."""
    return {
        "C example": [str(build / "piv_client"), "127.0.0.1", "{port}", str(design_constants(build, rate_hz)), "60"],
        "maglev client": [*MAGLEV, "client", "--controller", "piv", "--rate", f"{rate_hz:g}", "--port", "{port}"],
    }


#: a client that thinks THINK_S per reply: maglev's PIV, slowed (``--controller slow_piv:slow``)
SLOW_CLIENT = f"""
import time
from maglev.sim.builtin import PIVParams, piv

def slow(params: PIVParams, plant):
    law = piv(params, plant)
    step = law.step

    def thinking(t_s, ref_m, gap_meas_m):
        time.sleep({THINK_S!r})
        return step(t_s, ref_m, gap_meas_m)

    law.step = thinking
    return law

slow.Params = PIVParams
"""


def idle_session(directory: Path, duration_s: float) -> dict:
    """Lock-step with a client that takes THINK_S a reply: the server's metrics.json."""
    (directory / "slow_piv.py").write_text(SLOW_CLIENT)
    previous = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(directory), previous]))
    try:
        return session(
            [*MAGLEV, "client", "--controller", "slow_piv:slow", "--port", "{port}"], 1000.0, duration_s, "none"
        )
    finally:
        if previous is None:
            del os.environ["PYTHONPATH"]
        else:
            os.environ["PYTHONPATH"] = previous


def row(label: str, metrics: dict) -> dict:
    sil = metrics["sil"]
    rtt, jitter = sil["rtt_with_late_us"], sil.get("jitter_us") or {}
    return {
        "session": label,
        "ticks": sil["ticks"],
        "misses": sil["deadline_misses"],
        "miss_percent": 100 * (sil["deadline_miss_fraction"] or 0.0),
        "rtt_us": [rtt["p50"], rtt["p99"], rtt["max"]],
        "late_rtt_min_us": sil["late_rtt_min_us"],
        "lateness_us": [jitter.get("lateness_p50"), jitter.get("lateness_p99"), jitter.get("lateness_max")],
        "period_std_us": jitter.get("period_std"),
        "overruns": sil.get("overruns"),
        "kernel_drops": sil["kernel_drops"],
        "twin_cpu_percent": 100 * sil["twin_cpu_s"] / metrics["wall_time_s"],
        "machine_busy_cores": sil["machine_busy_cores"],
        "machine_steal_cores": sil.get("machine_steal_cores"),
        "status": metrics["status"],
    }


def _us(values) -> str:
    return " / ".join("–" if v is None else f"{v:,.0f}".replace(",", " ") for v in values)


def table(rows: list[dict]) -> str:
    lines = [
        "| session | ticks | deadline misses | RTT p50 / p99 / max (µs, late replies in) "
        "| quickest late reply (µs) | lateness p50 / p99 / max (µs) | period σ (µs) | overruns | kernel drops "
        "| twin CPU / wall | machine busy (cores) | of it, stolen by the host (cores) |",
        "|---|---:|---:|---|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        sigma = "–" if r["period_std_us"] is None else f"{r['period_std_us']:.0f}"
        busy = "?" if r["machine_busy_cores"] is None else f"{r['machine_busy_cores']:.2f}"
        steal = "?" if r.get("machine_steal_cores") is None else f"{r['machine_steal_cores']:.3f}"
        overruns = "–" if r["overruns"] is None else r["overruns"]
        misses = "–" if r["misses"] is None else f"{r['misses']} ({r['miss_percent']:.2f} %)"
        cpu = "–" if r["twin_cpu_percent"] is None else f"{r['twin_cpu_percent']:.0f} %"
        drops = "–" if r["kernel_drops"] is None else r["kernel_drops"]
        lines.append(
            f"| {r['session']} | {r['ticks']} | {misses} | {_us(r['rtt_us'])} | {_us([r['late_rtt_min_us']])} | "
            f"{_us(r['lateness_us'])} | {sigma} | {overruns} | {drops} | {cpu} | {busy} | {steal} |"
        )
    return "\n".join(lines)


def load_average() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f}, {five:.2f}, {fifteen:.2f}"


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_sil", description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=60.0, help="each real-time session [s] (default 60)")
    parser.add_argument("--rates", default="1000,500", help="control rates [Hz] (default 1000,500)")
    parser.add_argument("--no-hogs", action="store_true", help="skip the sessions with a spinning process a core")
    parser.add_argument("--out", help="also write the table (Markdown) here")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON too")
    args = parser.parse_args(argv)
    rates = [float(rate) for rate in args.rates.split(",")]
    header = [f"machine: {machine()}", f"before: {load_average()}"]
    print("\n".join(header), flush=True)
    rows = [bare_loop(min(args.duration, 5.0))]
    print(table(rows).splitlines()[-1], flush=True)
    with tempfile.TemporaryDirectory() as directory:
        build = Path(directory)
        build_c_client(build)
        plan = [(rate, name, False) for rate in rates for name in ("C example", "maglev client")]
        if not args.no_hogs:
            plan += [(rates[0], name, True) for name in ("C example", "maglev client")]
        for rate, name, hogs in plan:
            label = f"{name}, {rate:g} Hz" + (", a spinning process a core" if hogs else "")
            command = clients(build, rate)[name]
            if hogs:
                with cpu_hogs():
                    metrics = session(command, rate, args.duration)
            else:
                metrics = session(command, rate, args.duration)
            rows.append(row(label, metrics))
            print(table(rows[-1:]).splitlines()[-1], flush=True)
        idle = idle_session(build, min(args.duration, 10.0))
        rows.append(row(f"lock-step, a client thinking {THINK_S * 1e3:g} ms a reply (idle check)", idle))
    footer = [f"after: {load_average()}", f"command: python -m benchmarks.bench_sil --duration {args.duration:g}"]
    text = "\n".join([*header, "", table(rows), "", *footer])
    print("\n" + text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    result = {"machine": machine(), "rows": rows, "duration_s": args.duration}
    if args.json:
        json.dump(result, sys.stdout, indent=2)
    return result


if __name__ == "__main__":
    main()
