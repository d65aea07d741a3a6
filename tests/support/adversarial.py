"""Adversarial inputs over the whole command surface, and the one judge of their outcomes.

A case is a command line and the files it is handed (settings files, recordings, run and sweep
directories, a user's module), written into an empty working directory before the command runs
there.  The contract every case is judged against (README, "Commands"):

    ok         exit 0 (a run that lost the ball still exits 0: its status says so)
    refused    exit 2, no traceback, and the error in one line ``maglev CMD: error: …`` (argparse's
               usage line may stand before it)
    traceback  any other end: an exception, exit 1, or "Traceback" on stderr; always our bug
    hang       no answer within the case's time limit
    stray      a file written into the working directory outside ``--out`` and the inputs

The kinds of case (``KINDS``) follow what a user can hand over: option text, settings files,
recordings, run directories, sweep directories, paths, their own modules, and sizes.  Every
strategy keeps simulated runs short (the inputs are the point, not endurance).

``judge`` runs one case in-process in a directory of its own; ``tests/test_adversarial.py`` runs a
seeded sample, ``python -m benchmarks.soak_commands`` the long soak in worker processes that a hung
case cannot stop.
"""

from __future__ import annotations

import contextlib
import functools
import io
import json
import os
import sys
import tempfile
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from hypothesis import strategies as st

OUTCOMES = ("ok", "refused", "traceback", "hang", "stray")
#: the longest simulated time a case may ask for [s]
SHORT_S = "0.2"


@dataclass(frozen=True)
class Case:
    """A command line (``{out}`` and ``{cwd}`` stand for the case's output and working paths) and
    the files to write first: relative path → bytes, or a directory's name → None."""

    kind: str
    argv: tuple[str, ...]
    files: tuple[tuple[str, bytes | None], ...] = ()
    #: where the command may write, relative to the working directory (its ``--out``)
    out: str = "out"

    def describe(self) -> str:
        return f"[{self.kind}] maglev " + " ".join(self.argv)


@dataclass
class Outcome:
    kind: str  # one of OUTCOMES
    code: int | None
    stderr: str
    strays: list[str] = field(default_factory=list)


# ---- strategies --------------------------------------------------------------------------------
NUMBERS = st.sampled_from(
    ["0", "-1", "1", "nan", "inf", "-inf", "1e308", "1e-300", "1e-9", "abc", "", "1,5", "0x10", "1000", "250", "7"]
)
SCENARIOS = st.sampled_from(["servo", "regulatory", "delay", "step", "current-step", "imc-unstable", "nosuch"])
CONTROLLERS = st.sampled_from(["eimc", "piv", "lqr", "imc", "nosuch", ":x", "os:system", "usermod:Thing", "a:b:c"])
SET_KEYS = st.sampled_from(
    [
        "mass_kg",
        "km",
        "duration_s",
        "rate",
        "delay_ms",
        "seed",
        "setpoint_mm",
        "noise_std_mm",
        "controller_time_limit_s",
        "disturbance_force_N",
        "controller.lambda_s",
        "controller.theta_ms",
        "colour",
    ]
)


@st.composite
def option_text(draw) -> Case:
    """Any command with option values of every shape."""
    command = draw(st.sampled_from(["run", "design", "linearize", "analyze", "config", "list"]))
    if command == "run":
        argv = ["run", draw(SCENARIOS), "--quiet", "--out", "{out}", "--duration", SHORT_S]
        for _ in range(draw(st.integers(0, 3))):
            option = draw(st.sampled_from(["--rate", "--lambda", "--delay-ms", "--seed", "--controller", "--set"]))
            if option == "--set":
                argv += ["--set", f"{draw(SET_KEYS)}={draw(NUMBERS)}"]
            elif option == "--controller":
                argv += ["--controller", draw(CONTROLLERS)]
            else:
                argv += [option, draw(NUMBERS)]
        # keep the run short even if a --set duration_s was drawn
        argv += ["--duration", SHORT_S] if draw(st.booleans()) else []
    elif command == "design":
        argv = ["design", draw(st.sampled_from(["eimc", "piv", "lqr", "current", "imc", "nosuch"]))]
        argv += ["--rate", draw(NUMBERS)] if draw(st.booleans()) else []
        argv += ["--lambda", draw(NUMBERS)] if draw(st.booleans()) else []
        argv += ["--theta-ms", draw(NUMBERS)] if draw(st.booleans()) else []
    elif command == "linearize":
        argv = ["linearize", "--gap-mm", draw(NUMBERS)]
        argv += ["--chain", "--rate", draw(NUMBERS)] if draw(st.booleans()) else []
    elif command == "analyze":
        argv = ["analyze", "--out", "{out}", "--gap-mm", draw(NUMBERS)]
        argv += ["--lambda", draw(NUMBERS)] if draw(st.booleans()) else []
        argv += ["--controller", draw(CONTROLLERS)] if draw(st.booleans()) else []
    elif command == "config":
        argv = ["config", "--params-of", draw(CONTROLLERS)] if draw(st.booleans()) else ["config", "--schema"]
    else:
        argv = ["list"]
    return Case("option", tuple(argv))


def _nested_toml(depth: int) -> bytes:
    return ("".join(f"[{'.'.join(['t'] * (i + 1))}]\n" for i in range(depth))).encode()


SETTINGS_BODIES = st.one_of(
    st.binary(min_size=1, max_size=200),
    st.sampled_from(
        [
            b"\xff\xfe\x00garbage",
            "duration_s = 0.2\n".encode("utf-16"),
            _nested_toml(600),
            b"a = " + b"[" * 5000 + b"]" * 5000,
            b'{"a": ' * 3000 + b"1" + b"}" * 3000,
            b"duration_s = 0.2\n" + b"# padding\n" * 200_000,
            b"duration_s = 0.2\nmass_kg = -1\n",
            b'duration_s = 0.2\n[controller]\nname = "piv"\nlambda_s = 0.2\n',
            b'duration_s = 0.2\n[controller]\nname = "usermod:Thing"\n',
            b"[1, 2]",
            b"",
        ]
    ),
)


@st.composite
def settings_file(draw) -> Case:
    name = draw(st.sampled_from(["s.toml", "s.json", "s.txt", "s"]))
    body = draw(SETTINGS_BODIES)
    return Case("settings", ("run", "servo", "--quiet", "--out", "{out}", "--config", name), ((name, body),))


def _csv(rows: list[list[str]], header: str = "time_s,gap_meas_mm,current_A,voltage_V") -> bytes:
    return (header + "\n" + "\n".join(",".join(row) for row in rows) + "\n").encode()


@st.composite
def recording(draw) -> Case:
    """A recording as a user might hand one over: wrong units, wrong encodings, damaged."""
    n = draw(st.integers(0, 400))
    dt = draw(st.sampled_from([0.001, 1.0, 0.002, 0.0, -0.001]))
    gap_scale = draw(st.sampled_from([1.0, 1e-3, 1e3]))
    current_scale = draw(st.sampled_from([1.0, 1e3]))
    rows = [
        [f"{i * dt:.6f}", f"{(8.0 + 0.5 * ((i // 50) % 2)) * gap_scale:.6g}", f"{1.2 * current_scale:.6g}", "10"]
        for i in range(n)
    ]
    variant = draw(st.sampled_from(["plain", "latin1", "utf16", "long-field", "missing-column", "text", "mat"]))
    if variant == "plain":
        body = _csv(rows)
    elif variant == "latin1":
        body = _csv(rows, "time_s,gap_meas_mm,current_A,voltage_V,note_é").replace(b"\xc3\xa9", b"\xe9")
    elif variant == "utf16":
        body = _csv(rows).decode().encode("utf-16")
    elif variant == "long-field":
        body = _csv(rows) + b"1," + b"9" * 200_000 + b",1,1\n"
    elif variant == "missing-column":
        body = _csv([row[:2] for row in rows], "time_s,gap_meas_mm")
    elif variant == "text":
        body = draw(st.binary(max_size=300))
    else:
        body = b"MATLAB 5.0 MAT-file" + draw(st.binary(max_size=200))
    name = "rec.mat" if variant == "mat" else "rec.csv"
    argv = ["calibrate", name, "--quiet", "--out", "{out}"]
    if draw(st.booleans()):
        argv += [draw(st.sampled_from(["--fit", "--fix", "--rate", "--column"]))]
        argv += [draw(st.sampled_from(["km", "km,mass_kg", "km=abc", "inductance_H=1e-30", "inf", "1000", "x=y*2"]))]
    return Case("recording", tuple(argv), ((name, body),))


TRACE_HEADER = "time_s,gap_m,gap_meas_m,ref_m,current_A,current_cmd_A,voltage_V\n"


#: JSON values of every shape, with the keys a run or sweep file has among others
JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-(10**20), 10**20) | st.floats(allow_nan=False) | st.text(max_size=12),
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(
            st.sampled_from(["status", "scenario", "config", "metrics", "index", "variant", "points", "base"])
            | st.text(max_size=6),
            inner,
            max_size=5,
        )
    ),
    max_leaves=12,
)
CELLS = st.sampled_from(
    ["0.008", "1.2", "10", "nan", "inf", "-inf", "", "abc", "-1", "1e308", "0", "1,5"]
) | st.floats().map(repr)
JSON_FILE = st.one_of(
    JSON_VALUES.map(lambda v: json.dumps(v).encode()),
    st.binary(max_size=64),
    st.sampled_from([b"", b"{", b"not json", b"\xff\xfe"]),
)


@st.composite
def run_directory(draw) -> Case:
    """A run directory as ``maglev run`` writes one, damaged: any header, rows of any cells,
    a trace cut anywhere, a ``metrics.json`` of any JSON, bytes or none."""
    columns = draw(st.lists(st.sampled_from([*TRACE_HEADER.strip().split(","), "foo", ""]), max_size=9))
    rows = draw(st.lists(st.lists(CELLS, max_size=9), max_size=30))
    trace = (",".join(columns) + "\n" + "".join(",".join(row) + "\n" for row in rows)).encode()
    trace = trace[: draw(st.integers(0, len(trace)))] if draw(st.booleans()) else trace
    if draw(st.integers(0, 9)) == 0:
        trace = draw(st.binary(max_size=200))
    files: list[tuple[str, bytes | None]] = [("rundir", None), ("rundir/trace.csv", trace)]
    metrics = draw(st.none() | JSON_FILE)
    if metrics is not None:
        files.append(("rundir/metrics.json", metrics))
    argv = ("view", "rundir", "--html", "{out}/replay.html", "--no-wait")  # a replay takes no --out
    return Case("rundir", argv, tuple(files))


SWEEP_ARGV = ("sweep", "servo", "--grid", "lambda=0.2,0.3", "--set", f"duration_s={SHORT_S}", "--workers", "1")


@functools.cache
def _sweep_json() -> bytes:
    """The ``sweep.json`` that ``SWEEP_ARGV`` writes (its plan, made once by the command itself)."""
    from maglev.cli import main

    with tempfile.TemporaryDirectory() as root, contextlib.redirect_stdout(io.StringIO()):
        with contextlib.redirect_stderr(io.StringIO()):
            main([*SWEEP_ARGV, "--quiet", "--out", f"{root}/sw"])
        return Path(root, "sw", "sweep.json").read_bytes()


@st.composite
def sweep_directory(draw) -> Case:
    """``--resume DIR`` on a sweep directory that is damaged or from another sweep: its plan
    (``sweep.json``) this sweep's, edited, any JSON or bytes; its point files any names and contents."""
    which = draw(st.sampled_from(["this", "edited", "any"]))
    if which == "this":
        plan = _sweep_json()
    elif which == "edited":
        data = json.loads(_sweep_json())
        data[draw(st.sampled_from(sorted(data)))] = draw(JSON_VALUES)
        plan = json.dumps(data).encode()
    else:
        plan = draw(JSON_FILE)
    files: list[tuple[str, bytes | None]] = [("sw", None), ("sw/sweep.json", plan), ("sw/points", None)]
    for index in draw(st.lists(st.integers(-3, 4) | st.integers(99_990, 10**7), max_size=3, unique=True)):
        name = draw(st.sampled_from([f"{index:06d}.json", f"{index}.json", f"{index:06d}.txt"]))
        rows = st.lists(
            st.fixed_dictionaries({"index": st.integers(-2, 5), "status": st.sampled_from(["ok", "error", "x"])})
        )
        body = draw(JSON_FILE | rows.map(lambda r: json.dumps(r).encode()))
        files.append((f"sw/points/{name}", body))
    return Case("sweepdir", (*SWEEP_ARGV, "--resume", "sw"), tuple(files), out="sw")


@st.composite
def paths(draw) -> Case:
    """Output paths that name a file, a path under a file, a missing parent, a directory."""
    leaf = draw(st.text("abcxyz_-.", min_size=1, max_size=8).filter(lambda t: t not in (".", "..")))
    target = draw(st.sampled_from(["afile", f"afile/{leaf}", f"missing/{leaf}/out", "adir", f"/proc/{leaf}", ""]))
    command = draw(st.sampled_from(["run", "html", "calibrate"]))
    files = (("afile", b"x"), ("adir", None), ("adir/keep", b"k"))
    if command == "run":
        argv = ("run", "servo", "--quiet", "--duration", SHORT_S, "--out", target)
    elif command == "html":
        argv = ("view", "servo", "--duration", SHORT_S, "--no-wait", "--html", target, "--out", "{out}")
    else:
        argv = ("calibrate", "afile", "--quiet", "--out", target)
    return Case("path", argv, files, out="out" if command == "html" else target)


#: what a user's code raises (the process-control exceptions, SystemExit and KeyboardInterrupt, are
#: a program ending itself, not an error of its input, and stay out)
EXCEPTIONS = st.sampled_from(
    ["ZeroDivisionError", "RuntimeError", "ValueError", "TypeError", "KeyError", "AttributeError", "OSError",
     "MemoryError", "RecursionError", "NotImplementedError", "AssertionError", "IndexError", "StopIteration"]
)  # fmt: skip
RAISE = st.builds(lambda exc, msg: f"raise {exc}({msg!r})", EXCEPTIONS, st.text(max_size=20))


@st.composite
def module_body(draw) -> str:
    """A user's module: something at import, then ``Thing`` as anything from a literal to a
    controller class whose parts (dt, __init__, reset, step, linear_system) each may be wrong."""
    head = draw(
        st.sampled_from(["", "import math\n", "x = 1 / 0\n", "def broken(:\n", "import no_such_module_anywhere\n"])
    )
    head += f"{draw(RAISE)}\n" if draw(st.integers(0, 9)) == 0 else ""
    form = draw(st.sampled_from(["class", "class", "class", "literal", "factory", "none"]))
    if form == "literal":
        return head + f"Thing = {draw(st.sampled_from(['3', 'None', repr('s'), '[]', 'lambda: 1', 'math']))}\n"
    if form == "factory":
        return head + f"def Thing(params, plant):\n    {draw(RAISE)}\n"
    if form == "none":
        return head
    dt = draw(st.sampled_from(["plant.dt", "plant.dt", "float('nan')", "0.0", "-1.0", "'x'", "None", "plant.dt * 2"]))
    init = draw(st.sampled_from([f"self.dt = {dt}", f"self.dt = {dt}", draw(RAISE)]))
    step = draw(
        st.sampled_from(
            ["1.0", "1.2", "float('nan')", "float('inf')", "None", "'x'", "[1.0]", "1e308", "-5.0", "ref_m"]
        ).map(lambda value: f"return {value}")
        | RAISE
        | st.just("while True: pass")
    )
    body = head + "class Thing:\n"
    body += f"    def __init__(self, params, plant):\n        {init}\n"
    if draw(st.booleans()):
        body += f"    def reset(self, initial_gap_m=None):\n        {draw(st.sampled_from(['pass', draw(RAISE)]))}\n"
    body += f"    def step(self, t_s, ref_m, gap_m):\n        {step}\n"
    linear = draw(
        st.sampled_from(["", "raise", "return None", "return 3", "return __import__('control').tf([1], [1, 1])"])
    )
    if linear:
        body += f"    def linear_system(self):\n        {draw(RAISE) if linear == 'raise' else linear}\n"
    return body


@st.composite
def user_module(draw) -> Case:
    """``--controller usermod:Thing`` where usermod is whatever a user wrote."""
    body = draw(module_body())
    command = draw(st.sampled_from(["run", "analyze", "config"]))
    limit = ("--set", "controller_time_limit_s=0.5")  # a step that never returns is stopped within 0.625 s
    if command == "run":
        argv = (
            "run",
            "servo",
            "--quiet",
            "--duration",
            SHORT_S,
            "--out",
            "{out}",
            "--controller",
            "usermod:Thing",
            *limit,
        )
    elif command == "analyze":
        argv = ("analyze", "--out", "{out}", "--controller", "usermod:Thing", "--json", *limit)
    else:
        argv = ("config", "--params-of", "usermod:Thing")
    return Case("module", argv, (("usermod.py", body.encode()),))


@st.composite
def sizes(draw) -> Case:
    """Sizes beyond what a command takes: a huge Monte-Carlo or grid (past the 10 000 points a
    sweep takes), a run longer than the hour a run takes without --force, a control period of
    seconds or days, a settings file past its 1 MB."""
    which = draw(st.sampled_from(["monte-carlo", "grid", "grid2", "duration", "rate", "settings"]))
    if which == "monte-carlo":
        n = draw(st.integers(10_001, 10**15) | st.integers(-(10**6), 0))
        argv = ("sweep", "servo", "--monte-carlo", str(n), "--vary", "mass_kg=±5%", "--out", "{out}", "--workers", "1")
    elif which == "grid":
        count = draw(st.integers(10_001, 40_000))
        values = ",".join(str(0.1 + i * 1e-7) for i in range(count))
        argv = ("sweep", "servo", "--grid", f"lambda={values}", "--out", "{out}", "--workers", "1")
    elif which == "grid2":  # two settings whose product passes the bound, each well within it
        a = draw(st.integers(101, 3000))
        b = draw(st.integers(-(-10_001 // a), 3000))
        grid = (
            f"delay_ms={','.join(str(i * 1e-3) for i in range(a))}",
            f"lambda={','.join(str(0.1 + i * 1e-4) for i in range(b))}",
        )
        argv = ("sweep", "servo", "--grid", grid[0], "--grid", grid[1], "--out", "{out}", "--workers", "1")
    elif which == "duration":
        seconds = draw(st.floats(3600.5, 1e300) | st.sampled_from([float("inf"), 1e309]))
        argv = ("run", "servo", "--quiet", "--out", "{out}", "--duration", repr(seconds))
    elif which == "rate":
        hz = draw(st.floats(1e-300, 0.999) | st.floats(1001.0, 1e300))
        argv = ("run", "current-step", "--quiet", "--out", "{out}", "--rate", repr(hz))
    else:
        pad = draw(st.integers(1_000_001, 3_000_000))
        body = b"duration_s = 0.2\n# " + b"x" * pad + b"\n"
        return Case(
            "size", ("run", "servo", "--quiet", "--out", "{out}", "--config", "big.toml"), (("big.toml", body),)
        )
    return Case("size", argv)


KINDS = {
    "option": option_text(),
    "settings": settings_file(),
    "recording": recording(),
    "rundir": run_directory(),
    "sweepdir": sweep_directory(),
    "path": paths(),
    "module": user_module(),
    "size": sizes(),
}
CASES = st.one_of(*KINDS.values())


# ---- the judge ---------------------------------------------------------------------------------
def materialise(case: Case, workdir: Path) -> list[str]:
    """Write the case's files into ``workdir``; return the command line with its paths filled in."""
    for name, body in case.files:
        path = workdir / name
        if body is None:
            path.mkdir(parents=True, exist_ok=True)
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(body)
    return [arg.replace("{out}", str(workdir / "out")).replace("{cwd}", str(workdir)) for arg in case.argv]


def classify(code: int | None, stderr: str) -> str:
    """The outcome of an ended command from its exit code and standard error."""
    if "Traceback" in stderr or code not in (0, 2):
        return "traceback"
    if code == 0:
        return "ok"
    # a progress bar redraws its line with carriage returns: what a terminal shows is the last
    lines = [line.split("\r")[-1] for line in stderr.split("\n")]
    lines = [line for line in lines if line.strip()]
    error_lines = [line for line in lines if line.startswith("maglev") and ": error: " in line]
    usage = [line for line in lines if line.startswith(("usage:", " ")) or line.strip().startswith("[")]
    return "refused" if len(error_lines) == 1 and len(lines) == 1 + len(usage) else "traceback"


class _Hang(BaseException):
    """The case's time limit passed (raised from SIGALRM, so a Python-level loop is stopped)."""


def _hang(signum, frame):
    raise _Hang


def judge(case: Case, workdir: Path, limit_s: float = 60.0) -> Outcome:
    """Run one case in-process with ``workdir`` as its working directory and judge its end.

    A case still running after ``limit_s`` is a hang (SIGALRM in the main thread; one stuck in C
    is stopped only by the soak's worker processes)."""
    import signal

    from maglev.cli import main

    workdir.mkdir(parents=True, exist_ok=True)
    argv = materialise(case, workdir)
    before = {p.relative_to(workdir) for p in workdir.rglob("*")}
    err, cwd, path = io.StringIO(), os.getcwd(), list(sys.path)
    sys.path.insert(0, str(workdir))
    sys.modules.pop("usermod", None)
    os.chdir(workdir)
    previous = signal.signal(signal.SIGALRM, _hang)
    signal.setitimer(signal.ITIMER_REAL, limit_s)
    hung = False
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
            try:
                code: int | None = main(argv)
            except SystemExit as stop:  # argparse's own exit
                code = stop.code if isinstance(stop.code, int) else 2
            except _Hang:
                hung, code = True, None
            except BaseException:
                traceback.print_exc(file=err)
                code = None
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        os.chdir(cwd)
        sys.path[:] = path
        sys.modules.pop("usermod", None)
    allowed = Path(case.out) if case.out else None
    strays = sorted(
        str(p)
        for p in (q.relative_to(workdir) for q in workdir.rglob("*"))
        if p not in before
        and not p.name.startswith(".coverage")  # coverage.py's data from the case's own subprocesses (CI)
        and not (allowed and not allowed.is_absolute() and (p.is_relative_to(allowed) or allowed.is_relative_to(p)))
    )
    kind = "hang" if hung else classify(code, err.getvalue())
    return Outcome("stray" if strays and kind != "traceback" else kind, code, err.getvalue()[-2000:], strays)
