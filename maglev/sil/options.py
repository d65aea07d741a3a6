"""The settings of ``maglev serve`` and ``maglev client``, checked once: each error names its field."""

from __future__ import annotations

import ipaddress
import math
import socket
from dataclasses import dataclass

from maglev.sim.errors import ConfigError

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 47100
#: the reply budget in real time, as a fraction of the control period, when none is given: the
#: twin's own part of a tick (physics, current loop, trace: about 25 µs) fits in the rest
DEFAULT_DEADLINE_FRACTION = 0.9
PACES = ("realtime", "none")
#: how long a client waits for the twin by default [s]
CLIENT_TIMEOUT_S = 60.0


@dataclass(frozen=True)
class ServeOptions:
    """How the twin serves a remote controller.

    Attributes
    ----------
    host, port : where the twin listens (UDP); port 0 takes any free port.
    pace : ``realtime``, one tick per control period of wall time; ``none``, lock-step: each
        tick waits for its reply (up to ``timeout_s``), as fast as the controller answers.
    deadline_ms : in real time, how long after sending tick k's observation its reply may
        arrive [ms]; None: 90 % of the control period.  Must be below the period.
    timeout_s : how long the twin waits for a controller to announce itself, and, once one
        has, for a valid reply before it counts the controller as lost [s].
    allow_remote : listen on a host other than loopback (the datagrams are not authenticated).
    """

    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    pace: str = "realtime"
    deadline_ms: float | None = None
    timeout_s: float = 10.0
    allow_remote: bool = False

    def __post_init__(self):
        _check_port(self.port, allow_any=True)
        if self.pace not in PACES:
            raise ConfigError(f"pace = {self.pace!r}: must be one of {', '.join(PACES)}")
        if self.deadline_ms is not None and not _positive(self.deadline_ms):
            raise ConfigError(f"deadline_ms = {self.deadline_ms!r}: must be a number > 0 ms")
        if not _positive(self.timeout_s):
            raise ConfigError(f"timeout_s = {self.timeout_s!r}: must be a number > 0 s")
        if not is_loopback(self.host) and not self.allow_remote:
            raise ConfigError(
                f"host = {self.host!r}: not a loopback address; the twin listens on another "
                "host only with --allow-remote (anyone who can reach it can drive the twin)"
            )

    @property
    def realtime(self) -> bool:
        return self.pace == "realtime"

    def reply_budget_s(self, period_s: float) -> float:
        """How long a tick waits for its reply [s]: the deadline in real time, the timeout in lock-step."""
        if not self.realtime:
            return self.timeout_s
        if self.deadline_ms is None:
            return DEFAULT_DEADLINE_FRACTION * period_s
        if self.deadline_ms * 1e-3 >= period_s:
            raise ConfigError(
                f"deadline_ms = {self.deadline_ms!r}: must be below the control period "
                f"({period_s * 1e3:g} ms) in real time; lower --rate, or use --pace none"
            )
        return self.deadline_ms * 1e-3


@dataclass(frozen=True)
class ClientOptions:
    """Where ``maglev client`` finds the twin, and how long it waits for it.

    Attributes
    ----------
    host, port : the twin's address (UDP).
    timeout_s : how long the client waits for the twin to answer its announcement (a twin still
        building its run on a loaded machine may take seconds), and, once the run has started,
        how long a silence ends it [s].
    """

    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    timeout_s: float = CLIENT_TIMEOUT_S

    def __post_init__(self):
        _check_port(self.port, allow_any=False)
        if not _positive(self.timeout_s):
            raise ConfigError(f"timeout_s = {self.timeout_s!r}: must be a number > 0 s")
        resolve(self.host, self.port)


def resolve(host: str, port: int) -> tuple[int, tuple]:
    """(address family, socket address) of ``host``, or a ConfigError naming it."""
    try:
        family, _, _, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
    except (socket.gaierror, UnicodeError) as error:
        raise ConfigError(f"host = {host!r}: not an address this machine can resolve ({error})") from None
    return family, address


def is_loopback(host: str) -> bool:
    """Whether ``host`` resolves to a loopback address (127.0.0.0/8, ::1)."""
    _, address = resolve(host, 0)
    return ipaddress.ip_address(address[0]).is_loopback


def _check_port(port, allow_any: bool) -> None:
    low = 0 if allow_any else 1
    if isinstance(port, bool) or not isinstance(port, int) or not low <= port <= 65535:
        any_port = " (0: any free port)" if allow_any else ""
        raise ConfigError(f"port = {port!r}: must be an integer in [{low}, 65535]{any_port}")


def _positive(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0
