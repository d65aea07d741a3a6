"""``maglev client``: any position controller of the registry, run as the twin's remote side.

    announce (a datagram every 0.1 s until the twin answers; none within timeout_s: no twin)
    START            → controller.reset(x_b0)         the bumpless start an in-process run makes
    tick (k, t, r, y, I_m) → reply (k, controller.step(t, r, y))
    END, or no datagram for timeout_s, or the twin's port closed → done

The controller is built exactly as ``maglev run`` builds it (``sim.build.build_controller``)
from the same settings, so the same law can be compared in-process and over the wire.  The
twin's period is checked against the controller's on the first two ticks: a controller
designed for another rate is an error, not a silently wrong loop.
"""

from __future__ import annotations

import dataclasses
import math
import socket
import time
from collections.abc import Mapping
from dataclasses import dataclass

from maglev.sil.options import ClientOptions, resolve
from maglev.sil.protocol import COMMAND, END_SEQ, FIRST_CONTROL_SEQ, OBSERVATION, OBSERVATION_BYTES, START_SEQ
from maglev.sil.scheduling import short_time_slice
from maglev.sim.errors import ConfigError

ANNOUNCE_EVERY_S = 0.1
ANNOUNCEMENT = b"maglev client"


@dataclass(frozen=True)
class ClientSummary:
    """How a client session ended.

    ``ended``: ``end`` (the twin sent END), ``silence`` (no datagram for the timeout once the run
    had started), ``refused`` (the twin's port closed), ``no_twin`` (no answer to the announcement).
    """

    ended: str
    ticks_answered: int
    malformed: int
    cpu_s: float = 0.0  # the client's processor time while it answered


def run_client(controller, options: ClientOptions) -> ClientSummary:
    """Serve ``controller`` (a ``PositionController``) to the twin at ``options.host:port``."""
    family, address = resolve(options.host, options.port)
    with socket.socket(family, socket.SOCK_DGRAM) as sock:
        sock.connect(address)  # replies go to the twin; datagrams from anyone else are dropped by the kernel
        if not _announce(sock, options.timeout_s):
            return ClientSummary("no_twin", 0, 0)
        sock.settimeout(options.timeout_s)
        cpu_from = time.process_time()
        with short_time_slice():
            summary = _answer(sock, controller)
        return dataclasses.replace(summary, cpu_s=time.process_time() - cpu_from)


def _announce(sock: socket.socket, timeout_s: float) -> bool:
    """Announce until the twin's first datagram is waiting (it is then read by ``_answer``)."""
    end = time.monotonic() + timeout_s
    while (remaining := end - time.monotonic()) > 0:
        wait_s = min(ANNOUNCE_EVERY_S, remaining)
        try:
            sock.send(ANNOUNCEMENT)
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
    started, answered, malformed = False, 0, 0
    first, checked = None, False  # (seq, t_s) of the first tick, for the period check
    while True:
        try:
            size = sock.recv_into(buffer)
        except TimeoutError:
            return ClientSummary("silence", answered, malformed)
        except ConnectionRefusedError:
            return ClientSummary("refused", answered, malformed)
        if size != OBSERVATION_BYTES:
            malformed += 1
            continue
        seq, t_s, ref_m, gap_m, _current_A = unpack(buffer)
        if seq == END_SEQ:
            return ClientSummary("end", answered, malformed)
        if seq == START_SEQ:
            controller.reset(gap_m)
            started = True
            continue
        if seq >= FIRST_CONTROL_SEQ:
            continue  # a control message this client does not know
        if not started:  # START was lost: start at rest at the first measurement
            controller.reset(gap_m)
            started = True
        if first is None:
            first = (seq, t_s)
        elif not checked and seq > first[0]:
            _check_period((t_s - first[1]) / (seq - first[0]), controller.dt)
            checked = True
        try:
            sock.send(pack(seq, step(t_s, ref_m, gap_m)))
        except ConnectionRefusedError:
            return ClientSummary("refused", answered, malformed)
        answered += 1


def _check_period(twin_period_s: float, controller_period_s: float) -> None:
    if not math.isclose(twin_period_s, controller_period_s, rel_tol=1e-6):
        raise ConfigError(
            f"the twin ticks every {twin_period_s * 1e3:g} ms, the controller every "
            f"{controller_period_s * 1e3:g} ms: pass the twin's --rate "
            f"({1 / twin_period_s:g}) to maglev client"
        )


def client_command(overrides: Mapping, *, scenario: str | None, host: str, port: int, timeout_s: float) -> int:
    """``maglev client``: build the controller the settings name, serve it, print how it ended; the exit code
    (0 when the run ended, 3 when no twin answered)."""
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
    summary = run_client(controller, options)
    why = {
        "end": "the twin ended the run",
        "silence": f"the twin was silent for {options.timeout_s:g} s",
        "refused": "the twin's port closed",
        "no_twin": f"no twin answered within {options.timeout_s:g} s",
    }
    extra = f"; {summary.malformed} malformed datagrams ignored" if summary.malformed else ""
    print(
        f"maglev client: {summary.ticks_answered} ticks answered ({summary.cpu_s:.2f} s of CPU); "
        f"{why[summary.ended]}{extra}"
    )
    return 3 if summary.ended == "no_twin" else 0
