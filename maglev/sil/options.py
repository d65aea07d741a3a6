"""The settings of ``maglev serve`` and ``maglev client``: each a typed request (``maglev.request``),
checked once, each error a ``FieldError`` naming its field (``--port`` on the command line)."""

from __future__ import annotations

import ipaddress
import socket
from typing import Annotated, Literal, Self, get_args

from pydantic import Field, model_validator

from maglev.request import FieldError, Flag, ListenPort, Port, PositiveNumber, Request

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 47100
#: the reply budget in real time, as a fraction of the control period, when none is given: the
#: twin's own part of a tick (physics, current loop, trace: about 25 µs) fits in the rest
DEFAULT_DEADLINE_FRACTION = 0.9
Pace = Literal["realtime", "none"]
PACES: tuple[Pace, ...] = get_args(Pace)
#: how long a client waits for the twin by default [s]
CLIENT_TIMEOUT_S = 60.0


#: the longest wait for the other side [s]: a day (a socket's timeout takes no more sensibly)
MAX_TIMEOUT_S = 86400.0
#: how long one side waits for the other [s]
TimeoutS = Annotated[PositiveNumber, Field(le=MAX_TIMEOUT_S)]


class ServeOptions(Request):
    """How the twin serves a remote controller: ``maglev serve``'s request (``ServeOptions(port=0)``;
    a bad field is a ``FieldError`` naming it).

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
    port: ListenPort = DEFAULT_PORT
    pace: Pace = "realtime"
    deadline_ms: PositiveNumber | None = None
    timeout_s: TimeoutS = 10.0
    allow_remote: Flag = False

    @model_validator(mode="after")
    def _loopback(self) -> Self:
        if not is_loopback(self.host) and not self.allow_remote:
            raise FieldError(
                "host",
                "not a loopback address; the twin listens on another host only with {allow_remote=True} "
                "(anyone who can reach it can drive the twin)",
                self.host,
            )
        return self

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
            raise FieldError(
                "deadline_ms",
                f"must be below the control period ({period_s * 1e3:g} ms) in real time; lower the rate "
                "({rate_hz}), or run in lock-step ({pace} none)",
                self.deadline_ms,
            )
        return self.deadline_ms * 1e-3


class ClientOptions(Request):
    """Where ``maglev client`` finds the twin, and how long it waits for it (its request).

    Attributes
    ----------
    host, port : the twin's address (UDP).
    timeout_s : how long the client waits for the twin to answer its announcement (a twin still
        building its run on a loaded machine may take seconds), and, once the run has started,
        how long a silence ends it [s].
    """

    host: str = DEFAULT_HOST
    port: Port = DEFAULT_PORT
    timeout_s: TimeoutS = CLIENT_TIMEOUT_S

    @model_validator(mode="after")
    def _resolvable(self) -> Self:
        resolve(self.host, self.port)
        return self


def resolve(host: str, port: int) -> tuple[int, tuple]:
    """(address family, socket address) of ``host``, or a FieldError naming it."""
    try:
        family, _, _, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
    except (socket.gaierror, UnicodeError) as error:
        raise FieldError("host", f"not an address this machine can resolve ({error})", host) from None
    return family, address


def is_loopback(host: str) -> bool:
    """Whether ``host`` resolves to a loopback address (127.0.0.0/8, ::1)."""
    _, address = resolve(host, 0)
    return ipaddress.ip_address(address[0]).is_loopback
