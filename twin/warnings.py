"""MuJoCo's warnings, counted and kept instead of written to ``MUJOCO_LOG.TXT``.

MuJoCo reports a warning (``mju_warning``: "Nan, Inf or huge value in QACC …", "Too many
contacts …") through one process-wide user callback; with none installed it prints the text
and appends it to ``MUJOCO_LOG.TXT`` in the working directory, outside any output directory.
``captured_warnings()`` installs a callback for the extent of a ``with`` block that counts
the warnings and keeps the first few distinct texts, and restores the handler that was
installed before on every exit path:

    with captured_warnings() as warnings:
        ...                                   # build, step, roll out
    warnings.count, warnings.messages         # how many, and the first distinct texts

MuJoCo warns once per kind per ``MjData`` (``mj_warning`` counts repeats in
``data.warning`` without calling the callback again), so ``count`` is the number of warnings
MuJoCo raised, not the number of steps that were unstable.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field

import mujoco

#: At most this many distinct messages are kept (the count goes on).
MAX_MESSAGES = 5


@dataclass
class CapturedWarnings:
    """MuJoCo's warnings in a ``captured_warnings`` block: how many, and the first distinct texts."""

    count: int = 0
    messages: list[str] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)
    keep_texts: bool = False  # keep every text for ``take`` (a batch hands each to its member)
    _texts: list[str] = field(default_factory=list, repr=False, compare=False)

    @property
    def first(self) -> str:
        """The first warning's text ("" if there was none)."""
        return self.messages[0] if self.messages else ""

    def record(self, message: str) -> None:
        """Count one warning; keep its text if it is new and fewer than MAX_MESSAGES are kept."""
        text = str(message).strip()
        with self._lock:  # mujoco.rollout warns from its worker threads
            self.count += 1
            if len(self.messages) < MAX_MESSAGES and text not in self.messages:
                self.messages.append(text)
            if self.keep_texts:
                self._texts.append(text)

    def take(self) -> list[str]:
        """Every warning's text since the last ``take``, in order (to hand each to whoever
        raised it: ``twin.batch``); the count and the kept texts stay."""
        with self._lock:
            texts, self._texts = self._texts, []
        return texts


@contextlib.contextmanager
def captured_warnings(keep_texts: bool = False) -> Iterator[CapturedWarnings]:
    """Count MuJoCo's warnings in the block and keep their text; none reaches ``MUJOCO_LOG.TXT``.
    ``keep_texts``: keep every warning's text for ``take`` too."""
    captured = CapturedWarnings(keep_texts=keep_texts)
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(captured.record)
    try:
        yield captured
    finally:
        mujoco.set_mju_user_warning(previous)
