"""Software in the loop (``maglev serve``, ``maglev client``; ``docs/sil.md``): the wire format, the
datagrams the twin must survive, lock-step against the in-process run bit for bit, real time
within the issue's bounds, and every way a session ends.  Loopback only."""

import json
import math
import queue
import re
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from maglev.scenarios import registry
from maglev.scenarios.scenario import run_scenario
from maglev.sil.link import TwinEndpoint
from maglev.sil.options import ClientOptions, ServeOptions
from maglev.sil.protocol import (
    COMMAND_BYTES,
    END_SEQ,
    OBSERVATION,
    OBSERVATION_BYTES,
    START_SEQ,
    Verdict,
    decode_observation,
    encode_command,
    encode_observation,
    judge_reply,
)
from maglev.sil.remote import RemoteController
from maglev.sil.server import SilServer
from maglev.sim.build import build_controller
from maglev.sim.config import RunConfig
from maglev.sim.errors import ConfigError
from maglev.sim.loop import STOP, TRACE_COLUMNS
from maglev.sim.runner import prepare, run
from maglev.sim.status import RunStatus

PIV = {"controller": "piv"}


# ---- helpers ---------------------------------------------------------------------------------
@pytest.fixture
def processes():
    """Popen of ``maglev`` commands (or of a Python ``script``); every one still running at the
    end of the test is killed."""
    started = []

    def start(*args, script=None):
        program = [sys.executable, "-m", "maglev"] if script is None else [sys.executable, str(script)]
        proc = subprocess.Popen([*program, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        started.append(proc)
        return proc

    yield start
    for proc in started:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=30)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def wait_for_line(proc, text: str, timeout_s: float = 60.0) -> str:
    """The first line of ``proc``'s stdout that contains ``text`` (a failure if it ends, or
    ``timeout_s`` passes, first).  The rest of stdout is left for ``communicate``."""
    found = queue.Queue()

    def read():
        for line in proc.stdout:
            if text in line:
                found.put(line)
                return
        found.put(None)

    threading.Thread(target=read, daemon=True).start()
    try:
        line = found.get(timeout=timeout_s)
    except queue.Empty:
        pytest.fail(f"no {text!r} within {timeout_s} s")
    if line is None:
        pytest.fail(f"the process ended without printing {text!r}: {proc.stderr.read()}")
    return line


class ScriptedController(threading.Thread):
    """A controller written from docs/sil.md alone: a PIV behind a socket, with a ``script``
    deciding, tick by tick, which datagrams go back (``None``: answer normally)."""

    def __init__(self, address, config: RunConfig, script=lambda seq, command: None):
        super().__init__(daemon=True)
        self.law = build_controller(config)
        self.script = script
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(address)
        self.sock.settimeout(10.0)
        self.error = None

    def run(self):
        try:
            self.sock.send(b"hello")
            while True:
                seq, t, ref, gap, _ = OBSERVATION.unpack(self.sock.recv(64))
                if seq == END_SEQ:
                    return
                if seq == START_SEQ:
                    self.law.reset(gap)
                    continue
                command = self.law.step(t, ref, gap)
                datagrams = self.script(seq, command)
                for datagram in [encode_command(seq, command)] if datagrams is None else datagrams:
                    self.sock.send(datagram)
        except Exception as error:  # reported by the test
            self.error = error
        finally:
            self.sock.close()


# ---- the wire format ----------------------------------------------------------------------------
def test_datagrams_are_little_endian_fixed_size_and_exact():
    observation = encode_observation(3, 0.003, 9.0e-3, 9.0138e-3, 1.2345678901234567)
    assert len(observation) == OBSERVATION_BYTES == 40
    assert observation == (
        struct.pack("<Q", 3)
        + struct.pack("<d", 0.003)
        + struct.pack("<d", 9.0e-3)
        + struct.pack("<d", 9.0138e-3)
        + struct.pack("<d", 1.2345678901234567)
    )
    assert observation[:8] == b"\x03" + bytes(7)  # seq first, least significant byte first
    assert decode_observation(observation) == (3, 0.003, 9.0e-3, 9.0138e-3, 1.2345678901234567)  # float64: exact
    command = encode_command(2**40 + 1, -0.1)
    assert len(command) == COMMAND_BYTES == 16 and command == struct.pack("<Q", 2**40 + 1) + struct.pack("<d", -0.1)
    assert judge_reply(command, 2**40 + 1) == (Verdict.ACCEPTED, -0.1)
    assert (START_SEQ, END_SEQ) == (2**64 - 2, 2**64 - 1)
    assert decode_observation(encode_observation(END_SEQ, 0, 0, 0, 0)).is_control
    assert not decode_observation(observation).is_control
    with pytest.raises(ValueError, match="40 bytes"):
        decode_observation(observation[:39])


ABUSE = {  # name: (datagram, verdict), judged while tick 5 waits
    "garbage": (b"not a command", Verdict.MALFORMED),
    "empty": (b"", Verdict.MALFORMED),
    "short": (encode_command(5, 1.0)[:15], Verdict.MALFORMED),
    "long": (encode_command(5, 1.0) + b"\x00", Verdict.MALFORMED),
    "oversized": (bytes(1500), Verdict.MALFORMED),
    "observation echoed": (encode_observation(5, 0, 0, 0, 0), Verdict.MALFORMED),
    "stale seq": (encode_command(4, 1.0), Verdict.LATE),
    "future seq": (encode_command(6, 1.0), Verdict.WRONG_SEQ),
    "NaN": (encode_command(5, math.nan), Verdict.NON_FINITE),
    "+inf": (encode_command(5, math.inf), Verdict.NON_FINITE),
    "-inf": (encode_command(5, -math.inf), Verdict.NON_FINITE),
}


@pytest.mark.parametrize("name", ABUSE)
def test_each_bad_reply_gets_its_verdict(name):
    datagram, verdict = ABUSE[name]
    assert judge_reply(datagram, 5)[0] is verdict


# ---- the datagram abuse table, through the twin's socket ----------------------------------------
@pytest.fixture
def wire(plant):
    """(remote controller, its endpoint, the controller's socket, a stranger's socket) on loopback."""
    endpoint = TwinEndpoint("127.0.0.1", 0)
    controller, stranger = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    for sock in (controller, stranger):
        sock.bind(("127.0.0.1", 0))
        sock.connect(endpoint.address)
    controller.send(b"announce")
    assert endpoint.await_controller(2.0) == controller.getsockname()
    remote = RemoteController(endpoint, plant, 0.009, budget_s=0.05, timeout_s=10.0)
    yield remote, endpoint, controller, stranger
    for closable in (endpoint, controller, stranger):
        closable.close()


@pytest.mark.parametrize("name", [*ABUSE, "silence", "foreign"])
def test_a_bad_or_missing_reply_is_counted_and_the_last_command_held(wire, name):
    remote, endpoint, controller, stranger = wire
    controller.send(encode_command(0, 1.5))  # tick 0: a good reply, queued before the observation leaves
    assert remote.step(0.0, 0.009, 0.009) == 1.5
    for seq in range(1, 5):
        controller.send(encode_command(seq, 1.5))
        remote.step(seq * 1e-3, 0.009, 0.009)
    if name == "foreign":  # a well-formed reply for tick 5, from the wrong address
        stranger.send(encode_command(5, 2.5))
    elif name != "silence":
        controller.send(ABUSE[name][0])
    answered = name not in ("silence", "NaN", "+inf", "-inf")
    if answered:  # the good reply follows the bad datagram: it must still be taken
        controller.send(encode_command(5, 2.0))
    command = remote.step(5e-3, 0.009, 0.009)
    assert command == (2.0 if answered else 1.5)
    if name == "silence":
        expected = {}
    elif name == "foreign":
        expected = {Verdict.FOREIGN: 1}
    else:
        expected = {ABUSE[name][1]: 1}
    assert dict(endpoint.counts) == expected
    assert remote.deadline_misses == (1 if name == "silence" else 0)  # a NaN reply is an answer, rejected
    assert remote.held == (0 if answered else 1)
    controller.send(encode_command(6, 3.0))  # and the next tick is served as if nothing had happened
    assert remote.step(6e-3, 0.009, 0.009) == 3.0


def test_abusive_datagrams_in_a_whole_run_are_counted_and_change_nothing_else(tmp_path):
    """Lock-step: every 50th tick the controller sends garbage, a short, a long and a stale
    reply before its good one; every 97th it answers NaN.  The counts are exact, the NaN
    ticks hold the previous command, and the ball stays up."""
    overrides = PIV | {"duration_s": 1.0}

    def script(seq, command):
        if seq % 97 == 96:
            return [encode_command(seq, math.nan)]
        if seq % 50 == 49:
            return [
                b"\xff" * 7,
                encode_command(seq, command)[:12],
                encode_command(seq, command) + b"!",
                encode_command(seq - 1, 0.0),
                encode_command(seq, command),
            ]
        return None

    with SilServer("servo", overrides, ServeOptions(port=0, pace="none", timeout_s=10.0), out=tmp_path / "o") as server:
        client = ScriptedController(server.address, RunConfig().with_overrides(overrides), script)
        client.start()
        served = server.run()
    client.join(10.0)
    assert client.error is None and not client.is_alive()
    stats = served.statistics
    nan_ticks = [k for k in range(1000) if k % 97 == 96]
    abused = [k for k in range(1000) if k % 50 == 49 and k % 97 != 96]
    assert stats["rejected"] == {
        "late": len(abused),
        "wrong_seq": 0,
        "malformed": 3 * len(abused),
        "non_finite": len(nan_ticks),
        "foreign": 0,
    }
    assert stats["held_commands"] == len(nan_ticks) and stats["deadline_misses"] == 0
    command = served.result.trace["current_cmd_A"]
    assert all(command[k] == command[k - 1] for k in nan_ticks)
    assert served.result.outcome.status is RunStatus.OK and stats["ticks"] == 1000


# ---- the loop's stop request ---------------------------------------------------------------------
def test_the_loop_ends_where_on_progress_asks_and_keeps_what_it_ran():
    config = RunConfig(controller="piv", duration_s=0.2)
    whole = run(config, progress=False)
    stopped = run(prepare(config), progress=False, on_tick=lambda plant, k: STOP if k == 50 else None, tick_every=1)
    assert len(stopped.trace) == 50 and stopped.outcome.status is RunStatus.OK
    assert stopped.outcome.t_end_s == pytest.approx(0.049)
    for column in TRACE_COLUMNS:
        assert np.array_equal(stopped.trace[column], whole.trace[column][:50])


# ---- in-process against over the wire -------------------------------------------------------------
def test_lock_step_through_maglev_client_reproduces_the_in_process_run_exactly(tmp_path, processes):
    """--pace none, same settings and seed: the noise is drawn by the twin and float64 crosses the
    wire exactly, so PIV in another process gives the in-process trace bit for bit."""
    overrides = PIV | {"duration_s": 3.0, "seed": 7}
    options = ServeOptions(port=0, pace="none", timeout_s=30.0)
    with SilServer("servo", overrides, options, out=tmp_path / "sil") as server:
        client = processes("client", "--controller", "piv", "--port", str(server.address[1]))
        served = server.run()
    in_process = run_scenario(registry.get("servo"), overrides, progress=False).runs[0][1]
    assert len(served.result.trace) == len(in_process.trace) == 3000
    for column in TRACE_COLUMNS:
        assert np.array_equal(served.result.trace[column], in_process.trace[column]), column
    assert served.statistics["held_commands"] == 0
    out, err = client.communicate(timeout=30)
    assert client.returncode == 0, err
    assert "3000 ticks answered" in out and "the twin ended the run" in out


#: When a session misses the deadline bound on a machine that is not giving real-time service,
#: the miss is the machine's, not the link's, and the session is tried again (ATTEMPTS in all).
#: Not real-time service: other processes kept CONTENDED_CORES busy on average, or the machine
#: woke the twin's own sleeping thread more than UNRESPONSIVE_US late at its 99th percentile
#: (this shared machine is a virtual one: its host's load shows only as such latency).
CONTENDED_CORES = 0.5
UNRESPONSIVE_US = 500.0
ATTEMPTS = 2


def machine_was_busy(session: dict) -> bool:
    others, lateness_p99 = session["other_work_cores"], session["sil"]["jitter_us"]["lateness_p99"]
    return (others is not None and others >= CONTENDED_CORES) or lateness_p99 >= UNRESPONSIVE_US


def real_time_session(directory, start) -> dict:
    """``maglev serve`` (PIV servo, 10 s, real time) driven by ``maglev client``: the server's
    metrics.json, and the cores other work kept busy meanwhile (``other_work_cores``)."""
    port = str(free_port())
    server = start(
        "serve",
        "servo",
        "--controller",
        "piv",
        "--duration",
        "10",
        "--port",
        port,
        "--timeout",
        "60",
        "--out",
        str(directory),
    )
    client = start("client", "--controller", "piv", "--port", port, "--timeout", "60")
    server_out, server_err = server.communicate(timeout=120)
    client_out, client_err = client.communicate(timeout=60)
    assert server.returncode == 0, server_err
    assert client.returncode == 0 and "the twin ended the run" in client_out, client_err
    metrics = json.loads((directory / "metrics.json").read_text())
    sil = metrics["sil"]
    ours_s = sil["twin_cpu_s"] + float(re.search(r"\(([\d.]+) s of CPU\)", client_out).group(1))
    others = None if sil["machine_busy_cores"] is None else sil["machine_busy_cores"] - ours_s / metrics["wall_time_s"]
    return metrics | {"other_work_cores": others, "server_out": server_out}


def _service(session: dict) -> str:
    others = session["other_work_cores"]
    return (
        f"{100 * session['sil']['deadline_miss_fraction']:.2f} % deadline misses, "
        f"{'?' if others is None else f'{others:.2f}'} cores busy elsewhere, "
        f"the twin woken {session['sil']['jitter_us']['lateness_p99']:.0f} µs late (p99)"
    )


def test_real_time_piv_through_maglev_client_meets_the_issue_bounds(tmp_path, processes):
    """10 s of real time on loopback: at most 1 % of the ticks without their reply by the
    deadline, and PIV's tracking RMS within 10 % of the in-process run's.  A session that misses
    the deadline bound while the machine is not giving real-time service is tried again; if every
    attempt was so, the bounds are not checked (skip, with the numbers)."""
    sessions = []
    for attempt in range(ATTEMPTS):
        session = real_time_session(tmp_path / f"attempt-{attempt}", processes)
        sessions.append(session)
        sil = session["sil"]
        assert session["status"] == "ok" and sil["ticks"] == 10_000 and sil["pace"] == "realtime"
        assert 10.0 <= session["wall_time_s"] < 20.0  # paced: 10 s simulated took 10 s, give or take overruns
        assert 0 < sil["rtt_us"]["p50"] < sil["rtt_us"]["p99"] <= sil["rtt_us"]["max"]
        if sil["deadline_miss_fraction"] <= 0.01 or not machine_was_busy(session):
            break
    else:
        pytest.skip("the machine gave no real-time service in any attempt: " + "; ".join(map(_service, sessions)))
    assert sil["deadline_miss_fraction"] <= 0.01, (_service(session), session["server_out"])
    in_process = run_scenario(registry.get("servo"), PIV | {"duration_s": 10.0}, progress=False).runs[0][2]
    rms_sil, rms_in = session["metrics"]["tracking_rms_error_mm"], in_process["tracking_rms_error_mm"]
    assert abs(rms_sil / rms_in - 1) <= 0.10, (rms_sil, rms_in)


# ---- how a session ends ----------------------------------------------------------------------------
def test_no_controller_is_a_status_after_the_timeout_not_a_hang(tmp_path):
    start = time.monotonic()
    with SilServer("servo", PIV, ServeOptions(port=0, timeout_s=0.3), out=tmp_path / "none") as server:
        served = server.run()
    assert 0.3 <= time.monotonic() - start < 5.0
    assert served.result.outcome.status is RunStatus.NO_CONTROLLER and len(served.result.trace) == 0
    metrics = json.loads((tmp_path / "none" / "metrics.json").read_text())
    assert metrics["status"] == "no_controller" and "0.3 s" in metrics["message"]
    assert metrics["sil"]["ticks"] == 0 and metrics["sil"]["peer"] is None
    assert (tmp_path / "none" / "trace.csv").read_text().strip().startswith("time_s,")
    assert not (tmp_path / "none" / "figure.png").exists()  # nothing ran, nothing to draw


def test_a_controller_that_stops_answering_gets_its_command_held_then_a_clean_end(tmp_path):
    """Real time, levitating: the controller answers 300 ticks, then falls silent.  Every later
    tick holds its last command until the ball is lost or the controller is declared lost."""
    overrides = PIV | {"duration_s": 5.0, "initial": "levitating"}
    options = ServeOptions(port=0, timeout_s=0.5)
    with SilServer("servo", overrides, options, out=tmp_path / "silent") as server:
        client = ScriptedController(
            server.address, RunConfig().with_overrides(overrides), lambda seq, command: [] if seq >= 300 else None
        )
        client.start()
        served = server.run()
    client.join(10.0)
    assert client.error is None and not client.is_alive()  # it heard END
    result, stats = served.result, served.statistics
    rows = len(result.trace)
    assert result.outcome.status in (RunStatus.BALL_DROPPED, RunStatus.HIT_MAGNET, RunStatus.NO_CONTROLLER)
    assert 300 < rows < 5000 and stats["ticks"] == rows
    command = result.trace["current_cmd_A"]
    assert np.all(command[300:] == command[299])
    assert stats["deadline_misses"] >= rows - 300
    assert json.loads((tmp_path / "silent" / "metrics.json").read_text())["status"] == result.outcome.status.value


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=lambda sig: sig.name)
def test_a_signal_ends_serve_cleanly_with_complete_outputs_and_ends_the_client(tmp_path, processes, sig):
    port, out = str(free_port()), tmp_path / "stopped"
    server = processes(
        "serve",
        "servo",
        "--controller",
        "piv",
        "--duration",
        "60",
        "--port",
        port,
        "--timeout",
        "60",
        "--out",
        str(out),
    )
    client = processes("client", "--controller", "piv", "--port", port, "--timeout", "60")
    wait_for_line(server, "controller at")
    time.sleep(0.5)
    server.send_signal(sig)
    _, server_err = server.communicate(timeout=30)
    assert server.returncode == 128 + sig, server_err
    client_out, _ = client.communicate(timeout=30)
    assert client.returncode == 0 and "the twin ended the run" in client_out
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["sil"]["stopped_by"] == sig.name and metrics["status"] == "ok"
    assert f"stopped by {sig.name}" in metrics["message"]
    rows = len((out / "trace.csv").read_text().splitlines()) - 1
    assert rows == metrics["sil"]["ticks"] and 0 < rows < 60_000
    assert (out / "figure.png").stat().st_size > 0


def test_a_controller_designed_for_another_rate_is_refused_by_the_client(tmp_path):
    from maglev.sil.client import run_client

    overrides = PIV | {"duration_s": 1.0, "rate_hz": 500.0}
    with SilServer("servo", overrides, ServeOptions(port=0, pace="none", timeout_s=0.5), out=tmp_path / "o") as server:
        errors = []
        thread = threading.Thread(
            target=lambda: _capture(
                errors,
                run_client,
                build_controller(RunConfig(**PIV)),
                ClientOptions(port=server.address[1], timeout_s=2.0),
            )
        )
        thread.start()
        served = server.run()
    thread.join(10.0)
    assert len(errors) == 1 and isinstance(errors[0], ConfigError) and "--rate (500)" in str(errors[0])
    assert served.result.outcome.status is RunStatus.NO_CONTROLLER  # the twin saw it fall silent


def _capture(errors, fn, *args):
    try:
        fn(*args)
    except Exception as error:
        errors.append(error)


# ---- settings ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "values, field",
    [
        ({"host": "0.0.0.0"}, "--allow-remote"),
        ({"port": -1}, "port"),
        ({"port": 65536}, "port"),
        ({"port": "47100"}, "port"),
        ({"pace": "fast"}, "pace"),
        ({"deadline_ms": 0.0}, "deadline_ms"),
        ({"deadline_ms": math.nan}, "deadline_ms"),
        ({"timeout_s": 0.0}, "timeout_s"),
        ({"host": "no such host.invalid"}, "host"),
    ],
)
def test_bad_serve_settings_are_refused_naming_them(values, field):
    with pytest.raises(ConfigError, match=field.replace("-", r"\-")):
        ServeOptions(**values)


def test_loopback_is_the_default_and_another_host_needs_the_explicit_option():
    assert ServeOptions().host == "127.0.0.1"
    assert ServeOptions(host="0.0.0.0", allow_remote=True).host == "0.0.0.0"  # checked only, not bound
    with pytest.raises(ConfigError, match="below the control period"):
        ServeOptions(deadline_ms=1.0).reply_budget_s(1e-3)
    assert ServeOptions(deadline_ms=0.5).reply_budget_s(1e-3) == 5e-4
    assert ServeOptions(pace="none", timeout_s=3.0).reply_budget_s(1e-3) == 3.0


def test_serve_refuses_a_non_loopback_host_before_writing_anything(tmp_path, capsys):
    from maglev.cli import main

    assert main(["serve", "servo", "--host", "0.0.0.0", "--out", str(tmp_path / "x")]) == 2
    assert "--allow-remote" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


# ---- the documentation's example ------------------------------------------------------------------
def test_the_example_client_in_docs_sil_md_levitates_and_tracks(tmp_path, processes):
    """docs/sil.md's Python controller, run as written, against the lock-step twin."""
    text = (Path(__file__).resolve().parent.parent / "docs" / "sil.md").read_text()
    (tmp_path / "client.py").write_text(re.findall(r"```python\n(.+?)```", text, re.S)[-1])
    overrides = PIV | {"duration_s": 4.0}
    with SilServer("servo", overrides, ServeOptions(port=0, pace="none", timeout_s=20.0), out=tmp_path / "o") as server:
        client = processes(str(server.address[1]), script=tmp_path / "client.py")
        served = server.run()
    _, err = client.communicate(timeout=30)
    assert client.returncode == 0, err
    assert served.result.outcome.status is RunStatus.OK and served.statistics["held_commands"] == 0
    in_process = run_scenario(registry.get("servo"), overrides, progress=False).runs[0][2]["tracking_rms_error_mm"]
    assert abs(served.metrics["tracking_rms_error_mm"] / in_process - 1) <= 0.10  # the same gains, another filter
