"""A meshcat server of our own, bound to loopback by default, that ends with this process.

The server is ``maglev.view.meshcat_server`` in a child process (its web socket bound to ``host``
only); this side drives it through ``meshcat.Visualizer(zmq_url=…)``.
"""

from __future__ import annotations

import contextlib
import io
import select
import subprocess
import sys
import time
from typing import TYPE_CHECKING

from maglev.processes import die_with_parent

if TYPE_CHECKING:
    import meshcat

LOOPBACK = "127.0.0.1"


class ViewerUnavailable(RuntimeError):
    """meshcat is missing or its server cannot start."""


class MeshcatServer:
    """A meshcat server of our own (``maglev.view.meshcat_server``), bound to ``host`` (loopback by
    default), that ends with this process: stopped and reaped when the block exits (an
    exception, Ctrl-C, or SIGTERM/SIGHUP under ``maglev.processes.signals_end_the_run``), and
    sent SIGTERM by the kernel if this process dies any other way."""

    START_TIMEOUT_S = 20.0

    def __init__(self, host: str = LOOPBACK):
        self.host = host
        self.vis: meshcat.Visualizer | None = None
        self._proc: subprocess.Popen[bytes] | None = None

    def __enter__(self):
        try:
            import meshcat
        except ImportError as error:
            raise ViewerUnavailable(f"meshcat is not installed ({error}): pip install meshcat") from None
        proc = self._proc = subprocess.Popen(
            [sys.executable, "-u", "-m", "maglev.view.meshcat_server", "--host", self.host],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            bufsize=0,
            preexec_fn=die_with_parent,
            start_new_session=True,
        )
        try:
            urls = self._read_urls(proc)
            with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL; we print it ourselves
                self.vis = meshcat.Visualizer(zmq_url=urls["zmq_url"])
        except BaseException:
            self.stop()
            raise
        return self

    def _read_urls(self, proc: subprocess.Popen[bytes]) -> dict[str, str]:
        stdout, stderr = proc.stdout, proc.stderr
        assert stdout is not None and stderr is not None  # both are pipes
        urls: dict[str, str] = {}
        deadline = time.monotonic() + self.START_TIMEOUT_S
        while len(urls) < 2:
            ready, _, _ = select.select([stdout], [], [], max(0.0, deadline - time.monotonic()))
            line = stdout.readline().decode() if ready else ""  # unbuffered: select sees every byte
            if not line:
                error = stderr.read().decode() if proc.poll() is not None else "no answer"
                raise ViewerUnavailable(f"the meshcat server could not start: {error.strip()[-300:]}")
            key, _, value = line.strip().partition("=")
            if key in ("zmq_url", "web_url"):
                urls[key] = value
        return urls

    @property
    def url(self) -> str:
        if self.vis is None:
            raise RuntimeError("MeshcatServer.url outside its with block")
        return self.vis.url()

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc else None

    def __exit__(self, *exc):
        self.stop()
        return False

    def stop(self) -> None:
        if self.vis is not None:
            with contextlib.suppress(Exception):
                self.vis.window.zmq_socket.close(linger=0)
            self.vis = None
        proc, self._proc = self._proc, None
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if proc is not None:
            for stream in (proc.stdout, proc.stderr):
                if stream is not None:  # (both are pipes)
                    stream.close()
