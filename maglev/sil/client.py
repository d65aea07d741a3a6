"""``maglev client``: any position controller of the registry, run as the twin's remote side.

    announce "maglev-sil/2 <label>" every 0.1 s until the twin answers (none within timeout_s: no twin;
        "connection refused" while the twin is not up yet is waited out)
    START (64 bytes: the period)  → controller.reset(x_b0)    the bumpless start an in-process run makes;
                                    a START after the first tick (an answer to a late announcement) is ignored
    tick (k, t, r, y, I_m)        → reply (k, controller.step(t, r, y)), or step(t, r, y, I_m, None) for a
                                    controller that measures the current (the voltage is not sent)
    tick k again (re-sent)        → the same reply again, the law not stepped (lock-step retransmission)
    END, REFUSED (another client is served), no datagram for timeout_s, the twin's port closed → done

The controller is built exactly as ``maglev run`` builds it (``sim.build.build_controller``)
from the same settings, so the same law can be compared in-process and over the wire.  The
twin's period (in START; from a protocol-1 twin, from the first two ticks) is checked against
the controller's: a controller designed for another rate is an error, not a silently wrong loop.
"""

from __future__ import annotations

import dataclasses
import math
import socket
import time
from collections.abc import Mapping
from dataclasses import dataclass

from maglev.controllers.base import measures_current
from maglev.sil.options import ClientOptions, resolve
from maglev.sil.protocol import (
    COMMAND,
    END_SEQ,
    FIRST_CONTROL_SEQ,
    OBSERVATION,
    OBSERVATION_BYTES,
    REFUSED_SEQ,
    START_SEQ,
    START_V2,
    START_V2_BYTES,
    encode_announcement,
)
from maglev.sil.scheduling import short_time_slice
from maglev.sim.errors import ConfigError

ANNOUNCE_EVERY_S = 0.1


@dataclass(frozen=True)
class ClientSummary:
    """How a client session ended.

    ``ended``: ``end`` (the twin sent END), ``silence`` (no datagram for the timeout once the run
    had started), ``refused`` (the twin's port closed), ``busy`` (the twin refused us: it serves
    another controller), ``no_twin`` (no answer to the announcement).  ``repeats``: observations
    the twin re-sent, answered with the same reply.
    """

    ended: str
    ticks_answered: int
    malformed: int
    repeats: int = 0
    cpu_s: float = 0.0  # the client's processor time while it answered


def run_client(controller, options: ClientOptions, description: str = "") -> ClientSummary:
    """Serve ``controller`` (a ``PositionController``) to the twin at ``options.host:port``;
    ``description`` goes into the announcement (the twin records it)."""
    family, address = resolve(options.host, options.port)
    with socket.socket(family, socket.SOCK_DGRAM) as sock:
        sock.connect(address)  # replies go to the twin; datagrams from anyone else are dropped by the kernel
        if not _announce(sock, encode_announcement(description), options.timeout_s):
            return ClientSummary("no_twin", 0, 0)
        sock.settimeout(options.timeout_s)
        cpu_from = time.process_time()
        with short_time_slice():
            summary = _answer(sock, controller)
        return dataclasses.replace(summary, cpu_s=time.process_time() - cpu_from)


def _announce(sock: socket.socket, announcement: bytes, timeout_s: float) -> bool:
    """Announce until the twin's first datagram is waiting (it is then read by ``_answer``)."""
    end = time.monotonic() + timeout_s
    while (remaining := end - time.monotonic()) > 0:
        wait_s = min(ANNOUNCE_EVERY_S, remaining)
        try:
            sock.send(announcement)
            sock.settimeout(wait_s)
            sock.recv(OBSERVATION_BYTES, socket.MSG_PEEK)
            return True
        except TimeoutError:  # nothing came: announce again
            continue
        except ConnectionRefusedError:  # the twin is not up yet: its port refuses at once
            time.sleep(wait_s)
    return False


def _answer(sock: socket.socket, controller) -> ClientSummary:
    """Answer every tick until the run ends (module docstring); how it ended."""
    buffer = bytearray(65536)
    step, pack, unpack = controller.step, COMMAND.pack, OBSERVATION.unpack_from
    measuring = measures_current(controller)  # controllers.base: it reads I_m too
    started, answered, malformed, repeats = False, 0, 0, 0
    last_seq, last_reply = -1, b""
    first, checked = None, False  # (seq, t_s) of the first tick, for the period check
    while True:
        try:
            size = sock.recv_into(buffer)
        except TimeoutError:
            return ClientSummary("silence", answered, malformed, repeats)
        except ConnectionRefusedError:
            return ClientSummary("refused", answered, malformed, repeats)
        if size not in (OBSERVATION_BYTES, START_V2_BYTES):
            malformed += 1
            continue
        seq, t_s, ref_m, gap_m, current_A = unpack(buffer)
        if seq == END_SEQ:
            return ClientSummary("end", answered, malformed, repeats)
        if seq == REFUSED_SEQ:
            return ClientSummary("busy", answered, malformed, repeats)
        if seq == START_SEQ:
            if size == START_V2_BYTES and not checked:
                _check_period(START_V2.unpack_from(buffer)[5], controller.dt)
                checked = True
            if last_seq < 0:  # a START after the first tick answers a late announcement: not a reset
                controller.reset(gap_m)
                started = True
            continue
        if seq >= FIRST_CONTROL_SEQ or size != OBSERVATION_BYTES:
            continue  # a control message this client does not know
        if seq <= last_seq:  # the twin re-sent a tick (our reply was lost or slow): the same reply again
            reply = last_reply if seq == last_seq else b""
            repeats += 1
        else:
            if not started:  # START was lost: start at rest at the first measurement
                controller.reset(gap_m)
                started = True
            if first is None:
                first = (seq, t_s)
            elif not checked and seq > first[0]:
                _check_period((t_s - first[1]) / (seq - first[0]), controller.dt)
                checked = True
            reply = pack(seq, step(t_s, ref_m, gap_m, current_A, None) if measuring else step(t_s, ref_m, gap_m))
            last_seq, last_reply = seq, reply
            answered += 1
        if reply:
            try:
                sock.send(reply)
            except ConnectionRefusedError:
                return ClientSummary("refused", answered, malformed, repeats)


def _check_period(twin_period_s: float, controller_period_s: float) -> None:
    if not math.isclose(twin_period_s, controller_period_s, rel_tol=1e-6):
        raise ConfigError(
            f"the twin ticks every {twin_period_s * 1e3:g} ms, the controller every "
            f"{controller_period_s * 1e3:g} ms: pass the twin's --rate "
            f"({1 / twin_period_s:g}) to maglev client"
        )


def client_command(overrides: Mapping, *, scenario: str | None, host: str, port: int, timeout_s: float) -> int:
    """``maglev client``: build the controller the settings name, serve it, print how it ended; the exit code
    (0 when the run ended, 3 when no twin answered or it refused us)."""
    from maglev.scenarios import registry
    from maglev.sim.build import build_controller
    from maglev.sim.config import RunConfig

    options = ClientOptions(host=host, port=port, timeout_s=timeout_s)
    if scenario is not None:
        config = registry.get(scenario).configs(overrides)[0][1]
    else:
        config = RunConfig().with_overrides(overrides)
    controller = build_controller(config)
    print(
        f"maglev client: {config.controller_label} at {config.rate_hz:g} Hz for the twin at "
        f"udp://{options.host}:{options.port}",
        flush=True,
    )
    summary = run_client(controller, options, config.controller_label)
    why = {
        "end": "the twin ended the run",
        "silence": f"the twin was silent for {options.timeout_s:g} s",
        "refused": "the twin's port closed",
        "no_twin": f"no twin answered within {options.timeout_s:g} s",
        "busy": "the twin refused us: it is serving another controller",
    }
    extra = f"; {summary.malformed} malformed datagrams ignored" if summary.malformed else ""
    extra += f"; {summary.repeats} re-sent ticks answered again" if summary.repeats else ""
    print(
        f"maglev client: {summary.ticks_answered} ticks answered ({summary.cpu_s:.2f} s of CPU); "
        f"{why[summary.ended]}{extra}"
    )
    return 3 if summary.ended in ("no_twin", "busy") else 0
