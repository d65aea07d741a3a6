"""What the twin and the client ask of the Linux scheduler while they serve: low wake-up latency,
without privileges and without taking more than their share of the CPU.

- ``timer_slack``: the kernel may defer a sleeping thread's timer by its slack (50 µs by
  default) to batch wake-ups; 1 ns makes the twin wake when its tick is due.
- ``short_time_slice``: on Linux ≥ 6.12 (EEVDF) a thread may ask for a shorter time slice
  (``sched_setattr``'s ``sched_runtime``, 0.1 ms here; the default is 0.7 ms × (1 + log₂ CPUs)).
  A waking thread with a short slice has an early virtual deadline, so it preempts a CPU-bound
  neighbour at once instead of waiting for that neighbour's slice to run out.  Its share of
  the CPU is unchanged (it is weighted by nice, not by slice).

Both are best effort and restored on exit: elsewhere (another system, an older kernel, an
architecture whose syscall number is not listed) they do nothing.
"""

from __future__ import annotations

import contextlib
import ctypes
import platform
import struct
import sys

SLICE_NS = 100_000

_PR_SET_TIMERSLACK = 29
_PR_GET_TIMERSLACK = 30
#: (sched_setattr, sched_getattr) by machine
_SCHED_ATTR_SYSCALLS = {"x86_64": (314, 315), "aarch64": (274, 275)}
#: struct sched_attr, version 1: size, policy, flags, nice, priority, runtime, deadline, period, util min/max
_SCHED_ATTR = struct.Struct("=IIQiIQQQII")
_SCHED_OTHER = 0
_RUNTIME = 5  # sched_runtime's index in _SCHED_ATTR


def _libc():
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None


@contextlib.contextmanager
def timer_slack(slack_ns: int = 1):
    """This thread's timer slack at ``slack_ns`` while inside (module docstring)."""
    libc = _libc()
    previous = libc.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0) if libc is not None else -1
    if previous > 0:
        libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(slack_ns), 0, 0, 0)
    try:
        yield
    finally:
        if previous > 0:
            libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(previous), 0, 0, 0)


@contextlib.contextmanager
def short_time_slice(slice_ns: int = SLICE_NS):
    """This thread's time slice at ``slice_ns`` while inside, for a normal (SCHED_OTHER) thread
    (module docstring); the scheduler's default slice again on exit."""
    libc = _libc()
    attr = _get_attr(libc)
    changed = attr is not None and attr[1] == _SCHED_OTHER and _set_runtime(libc, attr, slice_ns)
    try:
        yield
    finally:
        if changed and attr is not None:  # (changed implies attr)
            _set_runtime(libc, attr, 0)  # 0: the default slice


def _get_attr(libc: ctypes.CDLL | None) -> list[int] | None:
    numbers = _SCHED_ATTR_SYSCALLS.get(platform.machine())
    if libc is None or numbers is None:
        return None
    buffer = ctypes.create_string_buffer(_SCHED_ATTR.size)
    if libc.syscall(numbers[1], 0, buffer, _SCHED_ATTR.size, 0) != 0:
        return None
    return list(_SCHED_ATTR.unpack(buffer.raw))


def _set_runtime(libc: ctypes.CDLL, attr: list[int], runtime_ns: int) -> bool:
    fields = list(attr)
    fields[0], fields[_RUNTIME] = _SCHED_ATTR.size, runtime_ns
    buffer = ctypes.create_string_buffer(_SCHED_ATTR.pack(*fields))
    return libc.syscall(_SCHED_ATTR_SYSCALLS[platform.machine()][0], 0, buffer, 0) == 0
