"""The link's statistics, as ``metrics.json`` reports them under ``"sil"``.

    ticks                  = replied + held_commands + (1 if the run ended at an unanswered tick: ended_at_tick)
    held_commands          = deadline_misses (real time; 0 in lock-step, where a tick waits for its reply)
    trace rows             = replied + held_commands
    deadline_miss_fraction = (ticks without a reply by their deadline) / ticks
    rtt_us                 = p50, p99 and max of send → arrival over the accepted replies [µs]
    rtt_with_late_us       = the same over the accepted and the late replies (the first to each tick)
    late_rtt_min_us        = the quickest late reply's round trip (> the reply budget, by definition)
    jitter_us.period_std   = σ of the interval between successive tick starts [µs] (real time)
    jitter_us.lateness_*   = p50, p99 and max of each tick's start after its due time [µs]
    machine_busy_cores     = processor time every process on the machine used during the run,
                             over its wall time (the load the timing figures were measured under)
    machine_steal_cores    = of it, the time a virtual machine's host ran something else while this
                             machine's cores wanted to run (/proc/stat's steal), over the wall time

Percentiles are numpy's (linear interpolation); a statistic of no samples is None.
"""

from __future__ import annotations

import os

import numpy as np

from maglev.sil.protocol import DatagramVerdict

#: the rejected datagrams, in the order metrics.json lists them
REJECTED = (
    DatagramVerdict.LATE,
    DatagramVerdict.DUPLICATE,
    DatagramVerdict.WRONG_SEQ,
    DatagramVerdict.MALFORMED,
    DatagramVerdict.CORRUPT,
    DatagramVerdict.NON_FINITE,
    DatagramVerdict.FOREIGN,
    DatagramVerdict.ANNOUNCEMENT,
)


def percentiles_us(samples_s, keys=("p50", "p99", "max")) -> dict[str, float | None]:
    """{p50, p99, max} of ``samples_s`` in µs (None for no samples)."""
    values = np.asarray(samples_s, dtype=float) * 1e6
    if values.size == 0:
        return dict.fromkeys(keys)
    q = {"p50": 50.0, "p99": 99.0, "max": 100.0}
    return {key: float(np.percentile(values, q[key])) for key in keys}


def machine_times_s() -> tuple[float, float] | None:
    """(busy, stolen) processor time of all of this machine's CPUs since boot [s] (/proc/stat):
    busy is all but idle and I/O wait, stolen included; stolen is the time a virtual machine's
    host gave its cores to something else while they wanted to run.  None where it cannot be read."""
    try:
        with open("/proc/stat") as stat:
            jiffies = [int(x) for x in stat.readline().split()[1:9]]
    except (OSError, ValueError):
        return None
    tick = os.sysconf("SC_CLK_TCK")
    return (sum(jiffies) - jiffies[3] - jiffies[4]) / tick, jiffies[7] / tick


def machine_cores(since: tuple[float, float] | None, wall_s: float) -> dict[str, float | None]:
    """``machine_busy_cores`` and ``machine_steal_cores`` over the ``wall_s`` since ``since``
    (``machine_times_s()`` then); None where /proc/stat could not be read."""
    now = machine_times_s()
    if since is None or now is None or not wall_s > 0:
        return {"machine_busy_cores": None, "machine_steal_cores": None}
    return {"machine_busy_cores": (now[0] - since[0]) / wall_s, "machine_steal_cores": (now[1] - since[1]) / wall_s}


def late_round_trips_s(late_replies, sent_ns) -> np.ndarray:
    """Send → arrival of each late reply [s], the first one to each tick (``late_replies``:
    (seq, arrival [ns]); ``sent_ns[k]``: when tick k was first sent)."""
    first: dict[int, int] = {}
    for seq, arrival_ns in late_replies:
        if seq < len(sent_ns) and seq not in first:
            first[seq] = arrival_ns - sent_ns[seq]
    return np.asarray(list(first.values()), dtype=float) * 1e-9


def sil_statistics(options, endpoint, remote, clock, period_s: float) -> dict:
    """The SIL block of metrics.json (module docstring); ``remote`` and ``clock`` may be None
    (no controller; lock-step has no clock)."""
    ticks = 0 if remote is None else remote.seq
    misses = 0 if remote is None else remote.deadline_misses
    drops, drops_from = endpoint.kernel_drops()
    out = {
        "pace": options.pace,
        "listen": f"{endpoint.address[0]}:{endpoint.address[1]}",
        "peer": endpoint.peer_text,
        "protocol": endpoint.peer_version,
        "period_ms": period_s * 1e3,
        "reply_budget_ms": options.reply_budget_s(period_s) * 1e3,
        "timeout_s": options.timeout_s,
        "arrival_times": "kernel" if endpoint.kernel_timestamps else "user",
        "clock": "monotonic",
        "ticks": ticks,
        "replied": 0 if remote is None else remote.replied,
        "deadline_misses": misses,
        "deadline_miss_fraction": misses / ticks if ticks else None,
        "held_commands": 0 if remote is None else remote.held,
        "ended_at_tick": None if remote is None or remote.ended is None else {"seq": ticks - 1, "why": remote.ended},
        "retransmissions": 0 if remote is None else remote.retransmissions,
        "rejected": {verdict.value: endpoint.counts[verdict] for verdict in REJECTED},
        "foreign_senders": list(endpoint.foreign_senders),
        "kernel_drops": drops,
        "kernel_drops_from": drops_from,
        "rtt_us": percentiles_us([] if remote is None else np.asarray(remote.rtt_ns, dtype=float) * 1e-9),
        "controller_lost_at_s": None if remote is None else remote.lost_at_s,
    }
    out["rtt_us"]["replies"] = 0 if remote is None else len(remote.rtt_ns)
    late_s: np.ndarray = np.empty(0) if remote is None else late_round_trips_s(endpoint.late_replies, remote.sent_ns)
    accepted_s: np.ndarray = np.empty(0) if remote is None else np.asarray(remote.rtt_ns, dtype=float) * 1e-9
    out["rtt_with_late_us"] = percentiles_us(np.concatenate([accepted_s, late_s])) | {
        "replies": len(accepted_s) + len(late_s)
    }
    out["late_rtt_min_us"] = float(np.min(late_s) * 1e6) if len(late_s) else None
    if clock is not None:
        starts = np.asarray(clock.starts_s)
        period_std = float(np.std(np.diff(starts)) * 1e6) if starts.size > 2 else None
        lateness = {f"lateness_{key}": value for key, value in percentiles_us(clock.lateness_s).items()}
        out["jitter_us"] = {"period_std": period_std} | lateness
        out["overruns"] = clock.overruns
    return out


def format_statistics(stats: dict) -> str:
    """The SIL block as the two or three lines ``maglev serve`` prints."""
    ticks, misses = stats["ticks"], stats["deadline_misses"]
    share = f" ({100 * misses / ticks:.2f} %)" if ticks else ""
    drops = stats["kernel_drops"]
    lines = [
        f"SIL ({stats['pace']}, reply budget {stats['reply_budget_ms']:g} ms): {ticks} ticks, {stats['replied']} "
        f"replied, {misses} deadline misses{share}, {stats['held_commands']} commands held, "
        f"{stats['retransmissions']} observations re-sent; kernel drops {'?' if drops is None else drops}; "
        "ignored: " + (", ".join(f"{name} {count}" for name, count in stats["rejected"].items() if count) or "none")
    ]
    rtt, late = stats["rtt_us"], stats["rtt_with_late_us"]
    if rtt["replies"]:
        with_late = ""
        if late["replies"] > rtt["replies"]:
            with_late = (
                f"; with the {late['replies'] - rtt['replies']} late replies: p50 {late['p50']:.0f} µs, "
                f"p99 {late['p99']:.0f} µs, max {late['max']:.0f} µs"
            )
        lines.append(
            f"round trip ({rtt['replies']} replies, {stats['arrival_times']} arrival times): p50 "
            f"{rtt['p50']:.0f} µs, p99 {rtt['p99']:.0f} µs, max {rtt['max']:.0f} µs{with_late}"
        )
    jitter = stats.get("jitter_us")
    if jitter and jitter["period_std"] is not None:
        lines.append(
            f"tick jitter: σ {jitter['period_std']:.0f} µs of the period; lateness p50 "
            f"{jitter['lateness_p50']:.0f} µs, p99 {jitter['lateness_p99']:.0f} µs, max "
            f"{jitter['lateness_max']:.0f} µs; {stats['overruns']} overruns"
        )
    return "\n".join(lines)
