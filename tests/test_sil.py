"""Software in the loop (``maglev serve``, ``maglev client``; ``docs/sil.md``): the wire format and
its checksum, the datagrams the twin must survive (lost, slow, repeated, corrupted, flooded,
foreign), waits that a stray signal cannot cut short, lock-step against the in-process run bit
for bit (Python and C clients, protocols 1, 2 and 3, at 1 kHz, 500 Hz and 250 Hz), readiness,
real time within the issue's bounds, one meaning per status, counters that add up, and every way
a session ends.  Loopback only; refusals in-process, one ``maglev serve`` process (SIGTERM)."""

import contextlib
import dataclasses
import json
import math
import os
import queue
import re
import shutil
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

from maglev.commands import serve as serve_command
from maglev.request import FieldError, option_namer
from maglev.scenarios import registry
from maglev.scenarios.scenario import run_scenario
from maglev.sil.link import TwinEndpoint
from maglev.sil.options import ClientOptions, ServeOptions
from maglev.sil.pacing import TickClock
from maglev.sil.protocol import (
    COMMAND_BYTES,
    END_SEQ,
    OBSERVATION,
    OBSERVATION_BYTES,
    REFUSED_SEQ,
    START_SEQ,
    START_V2,
    START_V2_BYTES,
    DatagramVerdict,
    TickMessage,
    checksum,
    decode_observation,
    encode_announcement,
    encode_command,
    encode_observation,
    encode_start,
    judge_reply,
    parse_announcement,
    seal,
    unseal,
)
from maglev.sil.remote import RETRANSMIT_FIRST_S, RemoteController
from maglev.sil.server import SilServer
from maglev.sil.stop import StopRequest
from maglev.sim.build import build_controller
from maglev.sim.config import RunConfig
from maglev.sim.errors import ConfigError
from maglev.sim.loop import STOP, TRACE_COLUMNS
from maglev.sim.runner import prepare, run
from maglev.sim.status import RunStatus

PIV = {"controller": "piv"}


# ---- helpers ---------------------------------------------------------------------------------
def end_all(started: list[subprocess.Popen]) -> None:
    """Kill every process a fixture started that is still running, and reap them all."""
    for proc in started:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=30)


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
    end_all(started)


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
    """A controller written from docs/sil.md alone: a PIV behind a socket, answering a re-sent tick
    with the same reply, with a ``script(seq, command, attempt)`` deciding which datagrams go back
    (``None``: the reply; ``attempt``: 0 for a tick's first observation, 1, 2 … for its repeats)."""

    def __init__(self, address, config: RunConfig, script=lambda seq, command, attempt: None, announce=b"hello"):
        super().__init__(daemon=True)
        self.law = build_controller(config)
        self.script = script
        self.announce = announce
        self.sock = socket.socket(socket.AF_INET6 if ":" in address[0] else socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(address)
        self.sock.settimeout(30.0)
        self.error = None
        self.refused = False
        self.starts: list[bytes] = []

    def run(self):
        try:
            self.sock.send(self.announce)
            last_seq, attempt, command = -1, 0, math.nan
            while True:
                datagram = self.sock.recv(128)
                seq, t, ref, gap, _ = OBSERVATION.unpack_from(datagram)
                if seq in (END_SEQ, REFUSED_SEQ):
                    self.refused = seq == REFUSED_SEQ
                    return
                if seq == START_SEQ:
                    self.starts.append(datagram)
                    if last_seq < 0:
                        self.law.reset(gap)
                    continue
                if seq < last_seq:
                    continue
                if seq == last_seq:
                    attempt += 1
                else:
                    last_seq, attempt, command = seq, 0, self.law.step(t, ref, gap)
                datagrams = self.script(seq, command, attempt)
                for datagram in [encode_command(seq, command)] if datagrams is None else datagrams:
                    self.sock.send(datagram)
        except Exception as error:  # reported by the test
            self.error = error
        finally:
            self.sock.close()


def serve_scripted(tmp_path, overrides, script=lambda seq, command, attempt: None, options=None, **server):
    """A lock-step session with a ScriptedController: (served, the controller) after both ended."""
    options = options or ServeOptions(port=0, pace="none", timeout_s=10.0)
    with SilServer("servo", overrides, options, out=tmp_path / "out", **server) as twin:
        client = ScriptedController(twin.address, RunConfig().with_overrides(overrides), script)
        client.start()
        served = twin.run()
    client.join(30.0)
    assert client.error is None and not client.is_alive()
    return served, client


def in_process(overrides) -> "object":
    """The in-process run of the same scenario and settings."""
    return run_scenario(registry.get("servo"), overrides, progress=False).runs[0][1]


def assert_same_trace(sil_trace, reference_trace):
    for column in TRACE_COLUMNS:
        assert np.array_equal(sil_trace[column], reference_trace[column]), column


def assert_resends_explained(stats: dict, scripted_resends: int, scripted_duplicates: int = 0) -> None:
    """Each re-sent observation either recovered a reply the script dropped or repeated a tick
    whose reply was merely slow (a loaded machine's > RETRANSMIT_FIRST_S), which the controller
    then answered twice: one more duplicate.  Nothing else re-sends."""
    slow = stats["rejected"]["duplicate"] - scripted_duplicates
    assert slow >= 0 and stats["retransmissions"] == scripted_resends + slow, stats


def assert_counts_add_up(stats: dict, rows: int) -> None:
    """docs/sil.md's identities: ticks = replied + held (+ 1 for a run that ended at an unanswered
    tick), held = deadline misses, the trace's rows = replied + held, one round trip per reply."""
    unfinished = 0 if stats["ended_at_tick"] is None else 1
    assert stats["ticks"] == stats["replied"] + stats["held_commands"] + unfinished, stats
    assert stats["held_commands"] == stats["deadline_misses"]
    assert rows == stats["replied"] + stats["held_commands"]
    assert stats["rtt_us"]["replies"] == stats["replied"]
    if unfinished:
        assert stats["ended_at_tick"]["seq"] == stats["ticks"] - 1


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
    assert judge_reply(command, 2**40 + 1) == (DatagramVerdict.ACCEPTED, -0.1)
    assert (START_SEQ, END_SEQ) == (2**64 - 2, 2**64 - 1)
    assert decode_observation(encode_observation(END_SEQ, 0, 0, 0, 0)).is_control
    assert not decode_observation(observation).is_control
    with pytest.raises(ValueError, match="40 bytes"):
        decode_observation(observation[:39])


ABUSE = {  # name: (datagram, verdict), judged while tick 5 waits
    "garbage": (b"not a command", DatagramVerdict.MALFORMED),
    "empty": (b"", DatagramVerdict.MALFORMED),
    "short": (encode_command(5, 1.0)[:15], DatagramVerdict.MALFORMED),
    "long": (encode_command(5, 1.0) + b"\x00", DatagramVerdict.MALFORMED),
    "oversized": (bytes(1500), DatagramVerdict.MALFORMED),
    "observation echoed": (encode_observation(5, 0, 0, 0, 0), DatagramVerdict.MALFORMED),
    "stale seq": (encode_command(4, 1.0), DatagramVerdict.LATE),
    "announcement": (encode_announcement("again"), DatagramVerdict.ANNOUNCEMENT),
    "future seq": (encode_command(6, 1.0), DatagramVerdict.WRONG_SEQ),
    "NaN": (encode_command(5, math.nan), DatagramVerdict.NON_FINITE),
    "+inf": (encode_command(5, math.inf), DatagramVerdict.NON_FINITE),
    "-inf": (encode_command(5, -math.inf), DatagramVerdict.NON_FINITE),
}


@pytest.mark.parametrize("name", ABUSE)
def test_each_bad_reply_gets_its_verdict(name):
    datagram, verdict = ABUSE[name]
    assert judge_reply(datagram, 5)[0] is verdict


def test_a_reply_to_an_answered_tick_is_a_duplicate_and_to_an_unanswered_one_late():
    answered = bytes([1, 1, 0, 1, 1])
    assert judge_reply(encode_command(3, 1.0), 5, answered)[0] is DatagramVerdict.DUPLICATE
    assert judge_reply(encode_command(2, 1.0), 5, answered)[0] is DatagramVerdict.LATE


def test_start_carries_the_period_and_version_to_a_protocol_2_client_only():
    start = TickMessage(START_SEQ, 0.0, 9e-3, 14e-3, 0.0)
    old = encode_start(start, 1, 1e-3, 9e-4, realtime=True)
    assert old == encode_observation(*start) and len(old) == OBSERVATION_BYTES  # protocol 1: unchanged
    new = encode_start(start, 2, 2e-3, 9e-4, realtime=False)
    assert len(new) == 64 and new[:40] == old  # the old fields where an old reader finds them
    assert START_V2.unpack(new)[5:] == (2e-3, 9e-4, 2, 0)
    assert parse_announcement(b"hello") == (1, None)  # any datagram: protocol 1
    assert parse_announcement(b"maglev-sil/2 my law\x00\n") == (2, "my law")
    assert parse_announcement(seal(b"maglev-sil/9")) == (3, None)  # a newer client gets what the twin speaks
    assert parse_announcement(b"maglev-sil/9") is None  # from protocol 3 on an announcement carries its CRC
    assert parse_announcement(encode_announcement("x" * 500)).description == "x" * 200
    sealed = encode_start(start, 3, 2e-3, 9e-4, realtime=True)
    assert len(sealed) == 68 and sealed[:64] == new[:56] + struct.pack("<II", 3, 1)
    assert sealed[64:] == struct.pack("<I", zlib.crc32(sealed[:64]))


def test_the_checksum_is_crc_32_and_any_corrupted_byte_is_caught():
    """CRC-32/ISO-HDLC's check value, and every single-byte corruption of a protocol-3 reply,
    observation and announcement judged corrupt (a CRC catches every burst of up to 32 bits)."""
    assert checksum(b"123456789") == 0xCBF43926
    reply = encode_command(5, 1.25, version=3)
    assert len(reply) == 20 and reply[:16] == encode_command(5, 1.25) and unseal(reply) == reply[:16]
    assert judge_reply(reply, 5, version=3) == (DatagramVerdict.ACCEPTED, 1.25)
    assert judge_reply(encode_command(5, 1.25), 5, version=3)[0] is DatagramVerdict.MALFORMED  # a protocol-2 reply
    observation = encode_observation(7, 0.007, 9e-3, 9.1e-3, 1.1, version=3)
    announcement = encode_announcement("PIV")
    rng = np.random.default_rng(35)
    for position in range(len(reply)):
        for flip in rng.integers(1, 256, 8):
            corrupted = bytearray(reply)
            corrupted[position] ^= int(flip)
            assert judge_reply(bytes(corrupted), 5, version=3)[0] is DatagramVerdict.CORRUPT
    for datagram in (observation, announcement):
        for position in range(len(datagram)):
            corrupted = bytearray(datagram)
            corrupted[position] ^= int(rng.integers(1, 256))
            assert unseal(bytes(corrupted)) is None
    assert parse_announcement(announcement[:-1] + bytes([announcement[-1] ^ 1])) is None  # counted corrupt
    assert judge_reply(announcement[:-1] + bytes([announcement[-1] ^ 1]), 5, version=3)[0] is DatagramVerdict.CORRUPT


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
    remote = RemoteController(endpoint, plant, 0.009, budget_s=0.05, timeout_s=10.0, clock=TickClock(1e-3))
    yield remote, endpoint, controller, stranger
    for closable in (endpoint, controller, stranger):
        closable.close()


@pytest.mark.parametrize("name", [*ABUSE, "silence", "foreign"])
def test_a_bad_or_missing_reply_is_counted_and_the_last_command_held(wire, name):
    """Real time (a deadline of 50 ms), tick 5: each bad datagram is counted and ignored; a
    missing reply holds the command; a non-finite one ends the run (NaN to the loop)."""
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
    non_finite = name in ("NaN", "+inf", "-inf")
    answered = name != "silence" and not non_finite
    if answered:  # the good reply follows the bad datagram: it must still be taken
        controller.send(encode_command(5, 2.0))
    command = remote.step(5e-3, 0.009, 0.009)
    if non_finite:
        assert not math.isfinite(command) and remote.ended == "non_finite"
    else:
        assert command == (2.0 if answered else 1.5) and remote.ended is None
    verdict = DatagramVerdict.DUPLICATE if name == "stale seq" else None  # tick 4 was answered: a repeat
    expected = (
        {} if name == "silence" else {DatagramVerdict.FOREIGN if name == "foreign" else verdict or ABUSE[name][1]: 1}
    )
    assert dict(endpoint.counts) == expected
    assert remote.deadline_misses == remote.held == (1 if name == "silence" else 0)
    if name == "foreign":
        assert stranger.recv(64)[:8] == struct.pack("<Q", REFUSED_SEQ)  # told, not ignored
        assert endpoint.foreign_senders == ["{}:{}".format(*stranger.getsockname())]
    controller.send(encode_command(6, 3.0))  # and the next tick is served as if nothing had happened
    assert remote.step(6e-3, 0.009, 0.009) == 3.0


def test_abusive_datagrams_in_a_whole_run_are_counted_and_change_nothing_else(tmp_path):
    """Lock-step: every 25th tick the controller sends garbage, a short, a long, a repeat of the
    previous reply and a reply to a tick not sent yet before its good one.  The counts are
    exact, nothing is held, and the trace is the in-process one bit for bit."""
    overrides = PIV | {"duration_s": 0.5}

    def script(seq, command, attempt):
        if seq % 25 == 24:
            return [
                b"\xff" * 7,
                encode_command(seq, command)[:12],
                encode_command(seq, command) + b"!",
                encode_command(seq - 1, 0.0),
                encode_command(seq + 1, 0.0),
                encode_command(seq, command),
            ]
        return None

    served, _ = serve_scripted(tmp_path, overrides, script)
    stats = served.statistics
    abused = len([k for k in range(500) if k % 25 == 24])
    rejected = {key: count for key, count in stats["rejected"].items() if count}
    assert rejected.pop("duplicate") >= abused  # more if a loaded machine made a reply slow (helper)
    assert rejected == {"malformed": 3 * abused, "wrong_seq": abused}
    assert stats["held_commands"] == 0 and stats["ticks"] == 500
    assert_resends_explained(stats, scripted_resends=0, scripted_duplicates=abused)
    assert served.result.outcome.status is RunStatus.OK
    assert_counts_add_up(stats, len(served.result.trace))
    assert_same_trace(served.result.trace, in_process(overrides).trace)


# ---- lock-step that the network cannot break ----------------------------------------------------
def test_a_lost_reply_is_recovered_by_retransmission_not_a_lost_controller(tmp_path):
    """Every 10th tick's first reply never reaches the twin: the twin re-sends that observation
    after RETRANSMIT_FIRST_S, the controller answers the repeat, and the run is the in-process one."""
    overrides = PIV | {"duration_s": 0.2}
    served, _ = serve_scripted(
        tmp_path, overrides, lambda seq, command, attempt: [] if seq % 10 == 3 and attempt == 0 else None
    )
    stats = served.statistics
    assert served.result.outcome.status is RunStatus.OK and stats["ticks"] == 200
    assert stats["held_commands"] == 0
    assert_resends_explained(stats, scripted_resends=20)
    assert served.result.wall_time_s >= 20 * RETRANSMIT_FIRST_S
    assert_counts_add_up(stats, len(served.result.trace))
    assert_same_trace(served.result.trace, in_process(overrides).trace)


def test_a_slow_reply_is_waited_for_and_its_repeats_are_idempotent(tmp_path):
    """One reply 1.5 s late (longer than the in-process controller_time_limit_s of 1 s, within
    --timeout 10 s): the run goes on; each re-sent observation got the same reply again, counted
    as a duplicate, and the law was stepped once per tick (the trace is the in-process one)."""
    overrides = PIV | {"duration_s": 0.3}

    def script(seq, command, attempt):
        if seq == 100 and attempt == 0:
            time.sleep(1.5)

    served, _ = serve_scripted(tmp_path, overrides, script)
    stats = served.statistics
    assert served.result.outcome.status is RunStatus.OK and stats["ticks"] == 300
    assert stats["retransmissions"] >= 4  # re-sent at 0.05, 0.15, 0.35 and 0.75 s at least
    assert stats["rejected"]["duplicate"] == stats["retransmissions"]
    assert stats["rtt_us"]["max"] >= 1.5e6
    assert_counts_add_up(stats, len(served.result.trace))
    assert_same_trace(served.result.trace, in_process(overrides).trace)


def test_a_silent_lock_step_client_is_no_controller_with_the_time(tmp_path):
    """The controller answers ticks 0–99, then nothing: after --timeout (0.5 s) of re-sending
    tick 100 the run ends no_controller at t = 0.1 s (not controller_error), the trace up to then."""
    overrides = PIV | {"duration_s": 1.0}
    options = ServeOptions(port=0, pace="none", timeout_s=0.5)
    served, _ = serve_scripted(tmp_path, overrides, lambda seq, command, attempt: [] if seq >= 100 else None, options)
    outcome, stats = served.result.outcome, served.statistics
    assert outcome.status is RunStatus.NO_CONTROLLER and outcome.error is None
    assert len(served.result.trace) == 100 and stats["controller_lost_at_s"] == pytest.approx(0.1)
    assert "0.100 s" in outcome.message and "0.5 s" in outcome.message
    assert stats["ended_at_tick"] == {"seq": 100, "why": "lost"}
    assert 1 <= stats["retransmissions"] <= 3  # at 0.05, 0.15 and 0.35 s: the backoff doubles
    assert_counts_add_up(stats, len(served.result.trace))


@pytest.mark.slow  # end to end, tens of seconds: run apart (python -m pytest -m slow)
def test_a_flood_that_makes_the_kernel_drop_datagrams_does_not_break_lock_step(tmp_path, processes):
    """A stranger floods the twin's port (1 kB datagrams) while a lock-step run goes on, with a
    receive buffer small enough that the kernel drops datagrams (replies among them): the drops
    are read and reported, the lost replies re-sent for, and the run is the in-process one."""
    overrides = PIV | {"duration_s": 0.3}
    flood = tmp_path / "flood.py"
    flood.write_text(
        "import socket, sys, time\n"
        "s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)\n"
        "s.connect(('127.0.0.1', int(sys.argv[1])))\n"
        "end = time.monotonic() + 60\n"
        "print('flooding', flush=True)\n"
        "while time.monotonic() < end:\n"
        "    try:\n"
        "        s.send(bytes(1024))\n"
        "    except OSError:\n"
        "        pass\n"
    )
    flooding = threading.Event()

    def script(seq, command, attempt):
        if seq == 5 and attempt == 0:
            flooding.wait(60.0)  # the rest of the run under the flood

    options = ServeOptions(port=0, pace="none", timeout_s=20.0)
    runs = []
    with SilServer("servo", overrides, options, out=tmp_path / "out", receive_buffer_bytes=4096) as twin:
        client = ScriptedController(twin.address, RunConfig().with_overrides(overrides), script)
        client.start()
        thread = threading.Thread(target=lambda: runs.append(twin.run()))
        thread.start()
        flooder = processes(str(twin.address[1]), script=flood)
        wait_for_line(flooder, "flooding")
        time.sleep(0.2)
        flooding.set()
        thread.join(120.0)
    flooder.kill()
    client.join(30.0)
    served = runs[0]
    assert client.error is None
    stats = served.statistics
    assert served.result.outcome.status is RunStatus.OK and stats["ticks"] == 300
    assert stats["rejected"]["foreign"] > 0 and len(stats["foreign_senders"]) == 1
    assert stats["kernel_drops"] > 0, stats
    assert_counts_add_up(stats, len(served.result.trace))
    assert_same_trace(served.result.trace, in_process(overrides).trace)


def test_a_second_client_is_refused_and_logged_once_and_the_first_is_served(tmp_path, capsys):
    """While a lock-step run serves its controller, `maglev client` tries to join: it is told
    (REFUSED) and exits 3 saying so; the twin logs its address once, a raw socket's five
    announcements are logged once more, and the first controller's run is untouched."""
    overrides = PIV | {"duration_s": 0.3}
    joined = threading.Event()

    def script(seq, command, attempt):
        if seq == 10 and attempt == 0:
            joined.wait(60.0)  # hold the run at tick 10 until the second client has been refused

    lines = []
    options = ServeOptions(port=0, pace="none", timeout_s=60.0)
    with SilServer("servo", overrides, options, out=tmp_path / "out") as twin:
        client = ScriptedController(twin.address, RunConfig().with_overrides(overrides), script)
        client.start()
        thread = threading.Thread(target=lambda: lines.append(twin.run(log=lines.append)))
        thread.start()
        from maglev.sil.client import client_command

        code = client_command(PIV, scenario=None, host="127.0.0.1", port=twin.address[1], timeout_s=30.0)
        stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        stranger.connect(twin.address)
        for _ in range(5):
            stranger.send(b"hello")
        stranger.settimeout(5.0)
        refusal = stranger.recv(64)
        stranger_address = "{}:{}".format(*stranger.getsockname())
        joined.set()
        thread.join(60.0)
        stranger.close()
    client.join(30.0)
    served = lines.pop()
    assert code == 3 and "refused us" in capsys.readouterr().out
    assert refusal[:8] == struct.pack("<Q", REFUSED_SEQ)
    refusals = [line for line in lines if "refused a second client" in line]
    # each sender logged once (another test's process may still be sending to a reused port: a third)
    senders = served.statistics["foreign_senders"]
    assert len(refusals) == len(senders) >= 2 and stranger_address in senders
    assert sum(stranger_address in line for line in refusals) == 1
    assert served.statistics["rejected"]["foreign"] >= 6
    assert served.result.outcome.status is RunStatus.OK and not client.refused
    assert_same_trace(served.result.trace, in_process(overrides).trace)


def test_an_explicit_out_under_runs_leaves_the_latest_link_where_it_was(tmp_path, monkeypatch):
    """``latest`` points at the newest default directory: a served run written to ``--out
    runs/serve/servo/mine`` does not move it (the one output policy, maglev.outputs)."""
    monkeypatch.chdir(tmp_path)
    default = Path("runs/serve/servo/20260101T000000Z")
    default.mkdir(parents=True)
    (default.parent / "latest").symlink_to(default.name)
    overrides = PIV | {"duration_s": 0.05}
    with SilServer("servo", overrides, ServeOptions(port=0, pace="none"), out=default.parent / "mine") as twin:
        client = ScriptedController(twin.address, RunConfig().with_overrides(overrides))
        client.start()
        served = twin.run()
    client.join(30.0)
    assert served.result.outcome.status is RunStatus.OK and (default.parent / "mine" / "trace.csv").exists()
    assert os.readlink(default.parent / "latest") == default.name


def test_a_repeated_announcement_is_answered_with_start_again(tmp_path):
    """A client whose START was lost announces again: the twin answers with the same START (and
    counts the announcement); the run is unaffected."""
    overrides = PIV | {"duration_s": 0.2}

    def script(seq, command, attempt):
        return [encode_announcement("again", version=2), encode_command(seq, command)] if seq == 5 else None

    with SilServer("servo", overrides, ServeOptions(port=0, pace="none"), out=tmp_path / "o") as twin:
        client = ScriptedController(
            twin.address,
            RunConfig().with_overrides(overrides),
            script,
            announce=encode_announcement("scripted", version=2),
        )
        client.start()
        served = twin.run()
    client.join(30.0)
    assert client.error is None and len(client.starts) == 2 and client.starts[0] == client.starts[1]
    assert START_V2.unpack(client.starts[0])[5:8] == (1e-3, 10.0, 2)  # the period, lock-step's budget, version
    assert served.statistics["rejected"]["announcement"] == 1 and served.statistics["protocol"] == 2
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert metrics["remote_controller"] == {"protocol": 2, "announced": "scripted"}
    assert_same_trace(served.result.trace, in_process(overrides).trace)


# ---- one meaning per status ---------------------------------------------------------------------
class NaNAt:
    """An in-process law that returns NaN at tick ``k``."""

    def __init__(self, law, k):
        self.law, self.k, self.dt, self.calls = law, k, law.dt, 0

    def reset(self, initial_gap_m=None):
        self.law.reset(initial_gap_m)

    def step(self, t_s, ref_m, gap_meas_m):
        self.calls += 1
        command = self.law.step(t_s, ref_m, gap_meas_m)
        return math.nan if self.calls == self.k + 1 else command


def test_a_non_finite_reply_is_controller_error_as_in_process(tmp_path):
    overrides = PIV | {"duration_s": 0.5}
    served, _ = serve_scripted(
        tmp_path, overrides, lambda seq, command, attempt: [encode_command(seq, math.nan)] if seq == 200 else None
    )
    config = registry.get("servo").configs(overrides)[0][1]
    prepared = prepare(config)
    local = run(dataclasses.replace(prepared, controller=NaNAt(prepared.controller, 200)), progress=False)
    sil = served.result
    assert sil.outcome.status is local.outcome.status is RunStatus.CONTROLLER_ERROR
    assert sil.outcome.t_end_s == local.outcome.t_end_s == pytest.approx(0.2)
    assert len(sil.trace) == len(local.trace) == 200 and "nan" in sil.outcome.message
    assert served.statistics["ended_at_tick"] == {"seq": 200, "why": "non_finite"}
    assert served.statistics["rejected"]["non_finite"] == 1
    assert_counts_add_up(served.statistics, len(sil.trace))
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["status"] == "controller_error" and metrics["error"]["type"] == "ControllerError"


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
    overrides = PIV | {"duration_s": 1.0, "seed": 7}
    options = ServeOptions(port=0, pace="none", timeout_s=30.0)
    with SilServer("servo", overrides, options, out=tmp_path / "sil") as server:
        client = processes("client", "--controller", "piv", "--port", str(server.address[1]))
        served = server.run()
    in_process = run_scenario(registry.get("servo"), overrides, progress=False).runs[0][1]
    assert len(served.result.trace) == len(in_process.trace) == 1000
    for column in TRACE_COLUMNS:
        assert np.array_equal(served.result.trace[column], in_process.trace[column]), column
    assert served.statistics["held_commands"] == 0 and served.statistics["protocol"] == 3
    assert_counts_add_up(served.statistics, 1000)
    out, err = client.communicate(timeout=30)
    assert client.returncode == 0, err
    assert "1000 ticks answered" in out and "the twin ended the run" in out
    written = np.genfromtxt(tmp_path / "sil" / "trace.csv", delimiter=",", names=True)  # lossless: 17 digits
    for name in ("time_s", "current_cmd_A", "current_A", "voltage_V"):
        assert np.array_equal(written[name], in_process.trace[name]), name
    assert np.array_equal(written["gap_mm"], in_process.trace["gap_m"] * 1e3)  # metres × 1000, exactly as computed
    metrics = json.loads((tmp_path / "sil" / "metrics.json").read_text())  # issue 23: not the twin's default eimc
    assert metrics["controller"] == "remote" and "controller" not in metrics["config"]
    assert "controller_params" not in metrics["config"]
    assert metrics["remote_controller"] == {"protocol": 3, "announced": "PIV"}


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


@pytest.mark.slow  # end to end, tens of seconds: run apart (python -m pytest -m slow)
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
    """… and the output is the one policy's (an OutputDir, file by file): the place checked when
    the server is built, the directory made only when it serves (a signal meanwhile leaves
    nothing), its marker gone at the end; an all-or-nothing OutputDir is refused."""
    from maglev.outputs import OutputDir

    with pytest.raises(ValueError, match="per-file"):
        SilServer("servo", PIV, ServeOptions(port=0), out=OutputDir.claim("serve", tmp_path / "x"))
    start = time.monotonic()
    with SilServer("servo", PIV, ServeOptions(port=0, timeout_s=0.3), out=tmp_path / "none") as server:
        assert not (tmp_path / "none").exists()
        served = server.run()
    assert sorted(p.name for p in (tmp_path / "none").iterdir()) == ["metrics.json", "trace.csv"]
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
            server.address,
            RunConfig().with_overrides(overrides),
            lambda seq, command, attempt: [] if seq >= 300 else None,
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
    assert_counts_add_up(stats, rows)
    assert json.loads((tmp_path / "silent" / "metrics.json").read_text())["status"] == result.outcome.status.value


def test_sigterm_ends_serve_cleanly_with_complete_outputs_and_ends_the_client(tmp_path, processes):
    """`maglev serve` as a process: it binds before it builds the run (a client announcing at once
    is served), and SIGTERM ends it with exit 143, complete outputs, and END to the client."""
    port, out = free_port(), tmp_path / "stopped"
    server = processes(
        "serve", "servo", "--controller", "piv", "--duration", "60", "--port", str(port), "--out", str(out)
    )
    assert "bound udp://127.0.0.1:" in wait_for_line(server, "bound")
    client = ScriptedController(("127.0.0.1", port), RunConfig(**PIV))  # announces while the twin builds
    client.start()
    wait_for_line(server, "controller at")
    time.sleep(0.3)
    server.send_signal(signal.SIGTERM)
    _, server_err = server.communicate(timeout=30)
    assert server.returncode == 128 + signal.SIGTERM, server_err
    client.join(30.0)
    assert client.error is None and not client.is_alive()  # it heard END
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["sil"]["stopped_by"] == "SIGTERM" and metrics["status"] == "stopped"
    assert "stopped by SIGTERM at t = " in metrics["message"] and metrics["t_end_s"] > 0
    rows = len((out / "trace.csv").read_text().splitlines()) - 1
    assert 0 < rows < 60_000
    assert_counts_add_up(metrics["sil"], rows)  # the cut-short tick is not a held command
    assert (out / "figure.png").stat().st_size > 0


def test_sigint_ends_a_lock_step_wait_at_once_as_stopped(tmp_path):
    """In-process: a client that stops answering at tick 100, Ctrl-C 0.3 s later: the wait ends at
    once (not after --timeout), the run is `stopped` at tick 100 with exit code 130."""
    overrides = PIV | {"duration_s": 5.0}
    options = ServeOptions(port=0, pace="none", timeout_s=30.0)
    silent = threading.Event()

    def script(seq, command, attempt):
        if seq >= 100:
            silent.set()
            return []
        return None

    def interrupt():
        silent.wait(30.0)
        time.sleep(0.3)
        signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)

    threading.Thread(target=interrupt, daemon=True).start()
    served, _ = serve_scripted(tmp_path, overrides, script, options)
    assert served.result.wall_time_s < 10.0  # the wait ended at the signal, not after the 30 s timeout
    assert served.exit_code == 130 and served.stopped_by == "SIGINT"
    assert served.result.outcome.status is RunStatus.STOPPED and len(served.result.trace) == 100
    assert served.statistics["ended_at_tick"] == {"seq": 100, "why": "stopped"}
    assert_counts_add_up(served.statistics, 100)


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
    assert served.statistics["ticks"] == 1 and served.statistics["ended_at_tick"]["why"] == "lost"


def _capture(errors, fn, *args):
    try:
        fn(*args)
    except Exception as error:
        errors.append(error)


# ---- settings ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "values, field",
    [
        ({"host": "0.0.0.0"}, "allow_remote=True"),
        ({"port": -1}, "port"),
        ({"port": 65536}, "port"),
        ({"port": True}, "port"),
        ({"port": "forty"}, "port"),
        ({"allow_remote": "yes"}, "allow_remote"),
        ({"hots": "127.0.0.1"}, "hots"),
        ({"pace": "fast"}, "pace"),
        ({"deadline_ms": 0.0}, "deadline_ms"),
        ({"deadline_ms": math.nan}, "deadline_ms"),
        ({"timeout_s": 0.0}, "timeout_s"),
        ({"host": "no such host.invalid"}, "host"),
    ],
)
def test_bad_serve_settings_are_refused_naming_them(values, field):
    """Each a FieldError naming its field as Python does (``allow_remote=True``; the command line's
    ``--allow-remote`` is the test below); the text the command line hands over is parsed."""
    with pytest.raises(FieldError, match=re.escape(field)):
        ServeOptions(**values)
    assert ServeOptions(port="47100", timeout_s="2.5", deadline_ms="0.5") == ServeOptions(
        port=47100, timeout_s=2.5, deadline_ms=0.5
    )


def test_loopback_is_the_default_and_another_host_needs_the_explicit_option():
    assert ServeOptions().host == "127.0.0.1"
    assert ServeOptions(host="0.0.0.0", allow_remote=True).host == "0.0.0.0"  # checked only, not bound
    with pytest.raises(FieldError, match="below the control period") as refused:
        ServeOptions(deadline_ms=1.0).reply_budget_s(1e-3)
    # the remedies named as each front-end names them: the rate is a run setting, the pace serve's own
    assert "lower the rate (rate_hz), or run in lock-step (pace none)" in str(refused.value)
    assert "lower the rate (--rate), or run in lock-step (--pace none)" in refused.value.shown(
        option_namer(serve_command.OPTIONS)
    )
    assert ServeOptions(deadline_ms=0.5).reply_budget_s(1e-3) == 5e-4
    assert ServeOptions(pace="none", timeout_s=3.0).reply_budget_s(1e-3) == 3.0


def test_an_address_that_is_not_this_machines_is_a_host_error_not_a_port_error():
    with pytest.raises(ConfigError, match=r"host = '192\.0\.2\.1': not an address of this machine"):
        TwinEndpoint("192.0.2.1", 0)  # TEST-NET-1: never assigned


def test_serve_refuses_a_non_loopback_host_before_writing_anything(tmp_path, capsys):
    from maglev.cli import main

    assert main(["serve", "servo", "--host", "0.0.0.0", "--out", str(tmp_path / "x")]) == 2
    assert "--allow-remote" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


# ---- the documentation's example ------------------------------------------------------------------
def test_the_example_client_in_docs_sil_md_is_maglevs_piv_bit_for_bit(tmp_path, processes):
    """docs/sil.md's Python controller, run as written with the constants `maglev design piv --rate
    500 --json` prints, against the lock-step twin at 500 Hz: the in-process run bit for bit."""
    text = (Path(__file__).resolve().parent.parent / "docs" / "sil.md").read_text()
    (tmp_path / "client.py").write_text(re.findall(r"```python\n(.+?)```", text, re.S)[-1])
    (tmp_path / "piv.json").write_text(design_json("piv", 500.0))
    overrides = PIV | {"duration_s": 2.0, "rate_hz": 500.0, "seed": 4}
    with SilServer("servo", overrides, ServeOptions(port=0, pace="none", timeout_s=20.0), out=tmp_path / "o") as server:
        client = processes(str(server.address[1]), str(tmp_path / "piv.json"), script=tmp_path / "client.py")
        served = server.run()
    _, err = client.communicate(timeout=30)
    assert client.returncode == 0, err
    assert served.result.outcome.status is RunStatus.OK and served.statistics["protocol"] == 3
    assert_same_trace(served.result.trace, in_process(overrides).trace)
    lonely = processes(str(free_port()), str(tmp_path / "piv.json"), "0.3", script=tmp_path / "client.py")
    _, err = lonely.communicate(timeout=30)
    assert lonely.returncode == 3 and "no twin answered" in err


# ---- protocol 1, tick 0, IPv6, the C client ------------------------------------------------------
#: the example client of docs/sil.md before protocol 2, verbatim: any announcement, a 40-byte START,
#: every control message a reset, no idea of repeats
PROTOCOL_1_CLIENT = """\
import math, socket, struct, sys

OBSERVATION, COMMAND = struct.Struct("<Qdddd"), struct.Struct("<Qd")  # little-endian, no padding
START, END, FIRST_CONTROL = 2**64 - 2, 2**64 - 1, 2**64 - 2**16
T, KFF, KP, KI, KV = 1e-3, 142.93, -194.2, -489.5, -2.477  # `maglev design piv`: A/m, A/m, A/(m·s), A·s/m
A = math.exp(-2 * math.pi * 75 * T)  # the velocity estimate's first-order filter, 75 Hz

sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.connect(("127.0.0.1", int(sys.argv[1]) if len(sys.argv) > 1 else 47100))
sock.settimeout(10.0)
sock.send(b"hello")  # any datagram announces the controller
integral = velocity = 0.0
while True:
    seq, t_s, ref_m, gap_m, current_A = OBSERVATION.unpack(sock.recv(64))
    if seq == END:
        break
    if seq >= FIRST_CONTROL:  # START: reset at rest at the starting gap; ignore any other control message
        integral, velocity, last_gap_m = 0.0, 0.0, gap_m
        continue
    error = ref_m - gap_m
    integral = min(max(integral + KI * T * error, -1.0), 1.0)
    velocity = A * velocity + (1 - A) * (gap_m - last_gap_m) / T
    last_gap_m = gap_m
    sock.send(COMMAND.pack(seq, KFF * ref_m + KP * error + integral - KV * velocity))
"""


def test_a_protocol_1_client_keeps_working_unchanged(tmp_path, processes):
    (tmp_path / "client.py").write_text(PROTOCOL_1_CLIENT)
    overrides = PIV | {"duration_s": 4.0}
    with SilServer("servo", overrides, ServeOptions(port=0, pace="none", timeout_s=20.0), out=tmp_path / "o") as server:
        client = processes(str(server.address[1]), script=tmp_path / "client.py")
        served = server.run()
    _, err = client.communicate(timeout=30)
    assert client.returncode == 0, err
    stats = served.statistics
    assert served.result.outcome.status is RunStatus.OK and stats["protocol"] == 1 and stats["held_commands"] == 0
    assert stats["rejected"]["malformed"] == 0  # its announcement is an announcement
    assert_counts_add_up(stats, 4000)
    reference_mm = registry.get("servo").metrics(in_process(overrides))["tracking_rms_error_mm"]
    assert abs(served.metrics["tracking_rms_error_mm"] / reference_mm - 1) <= 0.10  # the same gains, another filter


def test_tick_0_waits_for_a_slow_first_reply_in_real_time(tmp_path):
    """A client whose first step takes 30 ms (30 control periods): tick 0 is the handshake, so
    its reply is applied, not held, and the real-time schedule starts after it."""
    overrides = PIV | {"duration_s": 0.3, "seed": 3}

    def script(seq, command, attempt):
        if seq == 0 and attempt == 0:
            time.sleep(0.03)

    served, _ = serve_scripted(tmp_path, overrides, script, ServeOptions(port=0, timeout_s=5.0))
    reference = in_process(overrides).trace
    assert served.result.trace["current_cmd_A"][0] == reference["current_cmd_A"][0]  # tick 0's own reply
    assert served.statistics["rtt_us"]["max"] >= 30_000 and served.statistics["pace"] == "realtime"
    assert_counts_add_up(served.statistics, len(served.result.trace))


def test_the_twin_serves_over_ipv6_loopback(tmp_path):
    overrides = PIV | {"duration_s": 0.2}
    served, _ = serve_scripted(tmp_path, overrides, options=ServeOptions(host="::1", port=0, pace="none"))
    assert served.statistics["listen"].startswith("::1:") and served.result.outcome.status is RunStatus.OK
    assert_same_trace(served.result.trace, in_process(overrides).trace)


EXAMPLE_C = Path(__file__).resolve().parent.parent / "examples" / "sil-c"
#: CI runs the C client for longer (.ci/run); the default keeps the test suite quick
C_CLIENT_DURATION_S = float(os.environ.get("MAGLEV_SIL_C_DURATION_S", "2"))


@pytest.fixture(scope="module")
def c_client(tmp_path_factory):
    """examples/sil-c built with its Makefile by the system's C compiler (in a copy): a function of
    (port, rate [Hz], timeout [s]) that starts it with the constants `maglev design piv --rate HZ
    --json` prints."""
    if shutil.which("make") is None or shutil.which(os.environ.get("CC", "cc")) is None:
        pytest.skip("no C compiler (cc) or make on this machine")
    build = tmp_path_factory.mktemp("sil-c")
    shutil.copytree(EXAMPLE_C, build, dirs_exist_ok=True, ignore=shutil.ignore_patterns("piv_client", "*.json"))
    made = subprocess.run(["make", "-C", str(build)], capture_output=True, text=True)
    assert made.returncode == 0 and "warning" not in made.stderr, made.stderr
    started = []

    def start(port: int, rate_hz: float = 1000.0, timeout_s: float = 30.0) -> subprocess.Popen:
        constants = build / f"piv-{rate_hz:g}.json"
        if not constants.exists():
            constants.write_text(design_json("piv", rate_hz))
        proc = subprocess.Popen(
            [str(build / "piv_client"), "127.0.0.1", str(port), str(constants), f"{timeout_s:g}"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        started.append(proc)
        return proc

    yield start
    end_all(started)


def design_json(law: str, rate_hz: float) -> str:
    """What `maglev design LAW --rate HZ --json` prints (through the command's entry function)."""
    import io

    from maglev.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["design", law, "--rate", f"{rate_hz:g}", "--json"]) == 0
    return out.getvalue()


def serve_c_client(tmp_path, c_client, overrides, rate_hz: float, port: int = 0, before=None):
    """A lock-step session with the C client: (served, the client's stdout, stderr, exit code)."""
    options = ServeOptions(port=port, pace="none", timeout_s=30.0)
    client = before
    with SilServer("servo", overrides, options, out=tmp_path / "o") as server:
        client = client or c_client(server.address[1], rate_hz)
        served = server.run()
    out, err = client.communicate(timeout=30)
    return served, out, err, client.returncode


@pytest.mark.parametrize("rate_hz", [1000.0, 500.0, 250.0])
def test_the_c_client_in_lock_step_reproduces_the_in_process_piv_bit_for_bit(tmp_path, c_client, rate_hz):
    """examples/sil-c against `--pace none` at three rates: its period from START, its constants from
    `maglev design piv --rate HZ --json`; the twin's trace is `maglev run`'s bit for bit."""
    overrides = PIV | {"duration_s": C_CLIENT_DURATION_S, "seed": 11, "rate_hz": rate_hz}
    served, out, err, code = serve_c_client(tmp_path, c_client, overrides, rate_hz)
    samples = round(C_CLIENT_DURATION_S * rate_hz)
    assert code == 0 and f"{samples} ticks answered" in out, err
    assert served.result.outcome.status is RunStatus.OK and len(served.result.trace) == samples
    assert served.statistics["protocol"] == 3 and served.statistics["period_ms"] == pytest.approx(1e3 / rate_hz)
    assert_counts_add_up(served.statistics, samples)
    assert_same_trace(served.result.trace, in_process(overrides).trace)


def test_the_c_client_refuses_a_twin_at_another_rate_and_says_no_twin_with_exit_3(tmp_path, c_client):
    overrides = PIV | {"duration_s": 0.1, "rate_hz": 500.0}
    with SilServer("servo", overrides, ServeOptions(port=0, pace="none", timeout_s=0.5), out=tmp_path / "o") as server:
        client = c_client(server.address[1], 1000.0)
        served = server.run()
    _, err = client.communicate(timeout=30)
    assert client.returncode == 2 and "--rate 500" in err
    assert served.result.outcome.status is RunStatus.NO_CONTROLLER
    lonely = c_client(free_port(), 1000.0, timeout_s=0.3)
    _, err = lonely.communicate(timeout=30)
    assert lonely.returncode == 3 and "no twin answered" in err  # as `maglev client`


@pytest.mark.slow  # waits 12 s for the twin on purpose
def test_the_c_client_started_12_s_before_the_twin_is_served(tmp_path, c_client):
    """A client started well before its twin (a loaded machine took 13.6 s to start one) waits
    for it, its announcements refused meanwhile, and its run is the in-process one."""
    port = free_port()
    client = c_client(port, 1000.0, timeout_s=60.0)
    time.sleep(12.0)
    assert client.poll() is None  # still waiting
    overrides = PIV | {"duration_s": 1.0, "seed": 2}
    served, out, err, code = serve_c_client(tmp_path, c_client, overrides, 1000.0, port=port, before=client)
    assert code == 0 and "1000 ticks answered" in out, err
    assert served.result.outcome.status is RunStatus.OK
    assert_same_trace(served.result.trace, in_process(overrides).trace)


# ---- waits that wait (issue 35) -------------------------------------------------------------------
@contextlib.contextmanager
def signals_every(interval_s: float, sig=signal.SIGUSR1):
    """A no-op Python handler for ``sig``, and a thread that sends it to the main thread every
    ``interval_s``: each one leaves a byte in the stop request's wake-up socket, as the step
    watchdog's SIGALRM does (and any other signal a program catches)."""
    previous = signal.signal(sig, lambda signum, frame: None)
    done = threading.Event()
    main = threading.main_thread().ident

    def ping():
        while not done.wait(interval_s):
            signal.pthread_kill(main, sig)

    pinger = threading.Thread(target=ping, daemon=True)
    pinger.start()
    try:
        yield
    finally:
        done.set()
        pinger.join()
        signal.signal(sig, previous)


def test_a_signal_that_is_not_a_stop_does_not_end_a_wait(wire, plant):
    """Real time, a 0.5 s budget, a signal every 2 ms: a reply sent 20 ms after the observation is
    taken (not held), and the wait did last those 20 ms."""
    _, endpoint, controller, _ = wire
    remote = RemoteController(endpoint, plant, 0.009, budget_s=0.5, timeout_s=10.0, clock=TickClock(1e-3))
    controller.send(encode_command(0, 1.5))
    remote.step(0.0, 0.009, 0.009)
    with StopRequest() as stop, signals_every(0.002):
        remote._stop = stop
        replier = threading.Timer(0.02, lambda: controller.send(encode_command(1, 2.0)))
        began = time.monotonic()
        replier.start()
        command = remote.step(1e-3, 0.009, 0.009)
        waited_s = time.monotonic() - began
        replier.join()
    assert command == 2.0 and remote.deadline_misses == 0 and not stop.requested
    assert waited_s >= 0.02


#: how long the idle test's client thinks before each reply [s]
THINK_S = 2e-3


def test_a_lock_step_twin_idles_while_its_controller_thinks(tmp_path, processes):
    """Lock-step, a controller in another process that thinks THINK_S before each reply (the
    protocol-1 client with a sleep), a signal every 10 ms: the twin sleeps in select while it
    waits, so its processor time (this process's) is a small part of the run's wall time (the
    issue's target: under 40 %; a spinning wait takes all the time it gets the processor for).
    Not per tick: a tick's work after a sleep costs several times a hot loop's (cold caches, a
    wake-up; 0.5 ms against 0.06 ms measured here), and more under coverage's tracing."""
    thinking = PROTOCOL_1_CLIENT.replace("import math,", "import math, time,").replace(
        "    sock.send(COMMAND.pack(", f"    time.sleep({THINK_S!r})\n    sock.send(COMMAND.pack("
    )
    (tmp_path / "thinking.py").write_text(thinking)
    overrides = PIV | {"duration_s": 0.3}
    options = ServeOptions(port=0, pace="none", timeout_s=20.0)
    with signals_every(0.01), SilServer("servo", overrides, options, out=tmp_path / "o") as server:
        client = processes(str(server.address[1]), script=tmp_path / "thinking.py")
        served = server.run()
    _, err = client.communicate(timeout=30)
    stats, wall_s = served.statistics, served.result.wall_time_s
    assert client.returncode == 0 and served.result.outcome.status is RunStatus.OK, err
    assert stats["ticks"] == 300 and wall_s >= 300 * THINK_S
    assert stats["twin_cpu_s"] < 0.4 * wall_s, (stats["twin_cpu_s"], wall_s)


def test_in_real_time_a_reply_within_its_budget_is_never_counted_missed(tmp_path):
    """Real time, a prompt controller, a signal every 5 ms: every reply counted late reached the
    twin after its budget (its round trip is longer), so no tick was held whose reply came in time;
    and every held tick is one such late reply (or the run's last, unread)."""
    overrides = PIV | {"duration_s": 0.5, "initial": "levitating"}
    with signals_every(0.005):
        served, _ = serve_scripted(tmp_path, overrides, options=ServeOptions(port=0, timeout_s=5.0))
    stats = served.statistics
    assert stats["pace"] == "realtime" and stats["ticks"] > 0
    budget_us = stats["reply_budget_ms"] * 1e3
    if stats["late_rtt_min_us"] is not None:
        assert stats["late_rtt_min_us"] > budget_us, stats
    assert stats["deadline_misses"] <= stats["rejected"]["late"] + 1, stats
    assert_counts_add_up(stats, len(served.result.trace))
    # the load it ran under: busy cores, of them the host's steal (a part of busy, never more)
    busy, steal = stats["machine_busy_cores"], stats["machine_steal_cores"]
    assert busy is None or (steal is not None and 0 <= steal <= busy <= (os.cpu_count() or 1) * 1.05), stats


# ---- protocol 3: integrity ---------------------------------------------------------------------
class CorruptingLink(threading.Thread):
    """A UDP relay between a client and the twin that corrupts one byte (a random one, XOR a random
    non-zero value) of each datagram with probability ``p``: ticks and START to the client (not END
    or REFUSED, after which a client reads no more), every reply-sized one (20 bytes) to the twin.
    Counts what it corrupted, each way."""

    def __init__(self, twin_address, p: float, seed: int):
        super().__init__(daemon=True)
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.connect(twin_address)
        self.port = self.front.getsockname()[1]
        self.rng, self.p = np.random.default_rng(seed), p
        self.to_twin = self.to_client = self.ticks_to_client = 0
        self.done = threading.Event()

    def _maybe_corrupt(self, datagram: bytes) -> tuple[bytes, bool]:
        if self.rng.random() >= self.p:
            return datagram, False
        corrupted = bytearray(datagram)
        corrupted[int(self.rng.integers(len(datagram)))] ^= int(self.rng.integers(1, 256))
        return bytes(corrupted), True

    def run(self):
        import select

        client = None
        while not self.done.is_set():
            for sock in select.select([self.front, self.back], [], [], 0.05)[0]:
                if sock is self.front:
                    datagram, client = self.front.recvfrom(65536)
                    if len(datagram) == 20:
                        datagram, hit = self._maybe_corrupt(datagram)
                        self.to_twin += hit
                    self.back.send(datagram)
                elif client is not None:
                    datagram = self.back.recv(65536)
                    last = struct.unpack_from("<Q", datagram)[0] in (END_SEQ, REFUSED_SEQ)  # read once, or not at all
                    sent, hit = (datagram, False) if last else self._maybe_corrupt(datagram)
                    self.to_client += hit
                    self.ticks_to_client += hit and struct.unpack_from("<Q", datagram)[0] < 2**64 - 2**16
                    self.front.sendto(sent, client)

    def close(self):
        self.done.set()
        self.join(5.0)
        self.front.close()
        self.back.close()


def test_a_one_percent_corrupted_link_ends_ok_with_the_in_process_trace(tmp_path):
    """Lock-step through a link that corrupts 1 % of the datagrams each way, with `maglev client`'s
    protocol 3: every corrupted datagram is caught (the twin's `corrupt` count and the client's
    equal what the link did), each costs a re-send, and the trace is the in-process one."""
    from maglev.sil.client import run_client

    overrides = PIV | {"duration_s": 1.0, "seed": 5}
    summaries = []
    with SilServer("servo", overrides, ServeOptions(port=0, pace="none"), out=tmp_path / "o") as twin:
        link = CorruptingLink(twin.address, p=0.01, seed=35)
        link.start()
        client = threading.Thread(
            target=lambda: summaries.append(
                run_client(build_controller(RunConfig(**overrides)), ClientOptions(port=link.port, timeout_s=10.0))
            )
        )
        client.start()
        served = twin.run()
    client.join(30.0)
    link.close()
    stats, summary = served.statistics, summaries[0]
    assert served.result.outcome.status is RunStatus.OK and stats["protocol"] == 3 and summary.ended == "end"
    assert link.to_twin > 0 and link.ticks_to_client > 0
    assert stats["rejected"]["corrupt"] == link.to_twin and summary.corrupt == link.to_client
    assert stats["retransmissions"] >= link.to_twin + link.ticks_to_client
    assert_counts_add_up(stats, 1000)
    assert_same_trace(served.result.trace, in_process(overrides).trace)


def test_a_corrupt_announcement_is_not_taken_and_one_made_to_look_older_is_put_right(plant):
    """A protocol-3 announcement whose checksum fails announces nobody; one whose prefix was
    corrupted looks like protocol 1 (any datagram is one), and the client's next announcement
    raises it to 3 before tick 0 is answered: START and tick 0 then come sealed."""
    good = encode_announcement("PIV")
    with TwinEndpoint("127.0.0.1", 0) as endpoint, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
        client.connect(endpoint.address)
        client.settimeout(5.0)
        client.send(good[:-1] + bytes([good[-1] ^ 0x10]))
        assert endpoint.await_controller(0.2) is None and endpoint.counts[DatagramVerdict.CORRUPT] == 1
        client.send(good[:3] + b"X" + good[4:])
        assert endpoint.await_controller(2.0) == client.getsockname() and endpoint.peer_version == 1
        remote = RemoteController(endpoint, plant, 0.009, budget_s=0.05, timeout_s=5.0)
        remote.reset()
        assert len(client.recv(128)) == OBSERVATION_BYTES  # a protocol-1 START, which this client cannot check
        client.send(good)
        received = []

        def answer():
            while (datagram := client.recv(128)) and len(datagram) != OBSERVATION_BYTES + 4:
                received.append(datagram)
            assert unseal(datagram) is not None and OBSERVATION.unpack_from(datagram)[0] == 0
            client.send(encode_command(0, 1.5, version=3))

        thread = threading.Thread(target=answer)
        thread.start()
        command = remote.step(0.0, 0.009, 0.009)
        thread.join(5.0)
    assert command == 1.5 and endpoint.peer_version == 3 and endpoint.peer_description == "PIV"
    assert [len(d) for d in received] == [OBSERVATION_BYTES, START_V2_BYTES + 4]  # tick 0 as protocol 1, START 3
    assert remote.retransmissions >= 1  # tick 0 again, sealed (more than once only on a slow machine)


# ---- the kernel's drops ----------------------------------------------------------------------------
def test_the_kernel_drop_counter_counts_exactly_what_a_flood_lost():
    """A flood into a receive buffer that holds a few datagrams: what the twin read plus what the
    kernel says it dropped is what was sent."""
    sent = 300
    receiving = TwinEndpoint("127.0.0.1", 0, receive_buffer_bytes=4096)
    with receiving as endpoint, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as flood:
        flood.connect(endpoint.address)
        for _ in range(sent):
            flood.send(bytes(1024))
        assert endpoint.await_controller(1.0) == flood.getsockname()
        counted = None
        while True:  # until the kernel has handled every datagram (a loaded machine defers some)
            now = (1 + endpoint.counts[DatagramVerdict.ANNOUNCEMENT], endpoint.kernel_drops())  # the first announced
            if now == counted:
                break
            counted = now
            time.sleep(0.05)
            endpoint.await_controller(0.0)  # reads what is queued since: each a repeated announcement
        read, (drops, where) = counted
    assert where in ("/proc/net/udp", "SO_RXQ_OVFL") and 0 < drops < sent
    assert read + drops == sent, (read, drops)


# ---- readiness ---------------------------------------------------------------------------------------
def test_the_client_waits_for_a_twin_that_is_not_listening_yet(tmp_path):
    """`maglev client` started before the twin: "connection refused" meanwhile is waited out, and
    the run is the in-process one."""
    from maglev.sil.client import run_client

    port, summaries = free_port(), []
    overrides = PIV | {"duration_s": 0.2}
    client = threading.Thread(
        target=lambda: summaries.append(
            run_client(build_controller(RunConfig(**overrides)), ClientOptions(port=port, timeout_s=20.0))
        )
    )
    client.start()
    time.sleep(0.5)  # five announcements refused
    with SilServer("servo", overrides, ServeOptions(port=port, pace="none"), out=tmp_path / "o") as twin:
        served = twin.run()
    client.join(30.0)
    assert summaries[0].ended == "end" and summaries[0].ticks_answered == 200
    assert served.result.outcome.status is RunStatus.OK
    assert_same_trace(served.result.trace, in_process(overrides).trace)


def test_no_twin_is_exit_3_after_the_clients_timeout(capsys):
    from maglev.sil.client import client_command

    began = time.monotonic()
    assert client_command(PIV, scenario=None, host="127.0.0.1", port=free_port(), timeout_s=0.3) == 3
    assert 0.3 <= time.monotonic() - began < 5.0
    assert "no twin answered within 0.3 s" in capsys.readouterr().out


# ---- what `maglev design` gives a client ------------------------------------------------------------
def test_maglev_design_prints_every_constant_of_piv_and_lqr_exactly():
    """The JSON holds the design's float64 exactly (it parses back to the law's own numbers), the
    integral's limit and initial value, the law's order and its reset; `maglev design lqr` exists."""
    piv = json.loads(design_json("piv", 500.0))
    law = build_controller(RunConfig(controller="piv", rate_hz=500.0))
    assert piv["dt_s"] == law.dt == 0.002
    assert (piv["kp"], piv["ki"], piv["kv"], piv["kff"]) == (law._kp, law.design.ki_A_per_m_s, law._kv, law._kff)
    assert piv["integrator"] == {"limit_A": law.integrator.high, "initial_A": 0.0} and law.integrator.low == -1.0
    assert piv["discrete"]["velocity_filter"]["num_z"] == law.velocity.num_z.tolist()
    assert any("forward Euler" in line for line in piv["law"]) and piv["reset"]
    lqr = json.loads(design_json("lqr", 1000.0))
    lqr_law = build_controller(RunConfig(controller="lqr"))
    assert lqr["K_x"] == lqr_law.design.K_x.tolist() and lqr["K_q"] == lqr_law.design.K_q
    assert lqr["current_limits_A"] == [0.0, 3.0] and lqr["operating_gap_m"] == lqr_law.operating_gap_m


def test_serve_refuses_a_port_in_use_and_a_bad_scenario_before_writing_anything(tmp_path, capsys):
    """In-process, through the command's entry function: exit 2, one line naming the field."""
    from maglev.cli import main

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        assert main(["serve", "servo", "--port", str(port), "--out", str(tmp_path / "x")]) == 2
    assert f"port = {port}" in capsys.readouterr().err
    assert main(["serve", "no-such-scenario", "--port", "0", "--out", str(tmp_path / "y")]) == 2
    assert "no-such-scenario" in capsys.readouterr().err
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_the_c_client_through_a_one_percent_corrupting_link_is_bit_for_bit(tmp_path, c_client):
    """The C example's CRC-32 catches every corrupted datagram (its count and the twin's equal
    what the link did) and the lock-step run is the in-process one."""
    overrides = PIV | {"duration_s": 1.0, "seed": 9}
    with SilServer("servo", overrides, ServeOptions(port=0, pace="none"), out=tmp_path / "o") as twin:
        link = CorruptingLink(twin.address, p=0.01, seed=36)
        link.start()
        client = c_client(link.port, 1000.0)
        served = twin.run()
    out, err = client.communicate(timeout=30)
    link.close()
    assert client.returncode == 0 and f"1000 ticks answered, {link.to_client} corrupt datagrams dropped" in out, err
    assert link.to_twin > 0 and link.ticks_to_client > 0
    assert served.statistics["rejected"]["corrupt"] == link.to_twin
    assert_same_trace(served.result.trace, in_process(overrides).trace)
