"""MuJoCo's warnings, counted and kept instead of written to ``MUJOCO_LOG.TXT``.

MuJoCo reports a warning (``mju_warning``: "Nan, Inf or huge value in QACC", "simulation is
unstable" …) through its user warning callback; with none installed it prints it and
appends it to ``MUJOCO_LOG.TXT`` in the working directory.  ``captured_warnings()`` installs
a callback for the duration of a ``with`` block that counts the warnings and keeps their
text, and restores the default handler on every exit path:

    with captured_warnings() as warnings:
        ...                                   # step, roll out
    warnings.count, warnings.messages         # how many, and what they said
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field

import mujoco

#: At most this many messages are kept (the count goes on).
MAX_MESSAGES = 100


@dataclass
class CapturedWarnings:
    """MuJoCo's warnings in a ``captured_warnings`` block: how many, and the first messages."""

    count: int = 0
    messages: list[str] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    def _record(self, message: str) -> None:
        with self._lock:  # mujoco.rollout warns from its worker threads
            self.count += 1
            if len(self.messages) < MAX_MESSAGES:
                self.messages.append(str(message).strip())


@contextlib.contextmanager
def captured_warnings() -> Iterator[CapturedWarnings]:
    """Count MuJoCo's warnings in the block and keep their text; none reaches ``MUJOCO_LOG.TXT``."""
    captured = CapturedWarnings()
    mujoco.set_mju_user_warning(captured._record)
    try:
        yield captured
    finally:
        mujoco.set_mju_user_warning(None)
