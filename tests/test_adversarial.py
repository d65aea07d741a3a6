"""Every input a user can hand the twin ends in a status or one line naming it (exit 2), never a
traceback, a hang or a file outside ``--out``: the reproducers of what once failed, and a seeded
sample of the generator whose long run is ``python -m benchmarks.soak_commands``."""

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from tests.support.adversarial import KINDS, Case, _nested_toml, judge

SHORT = ("--duration", "0.2")


def _module(body: str) -> tuple[tuple[str, bytes], ...]:
    return (("usermod.py", body.encode()),)


HANGING_STEP = (
    "class Thing:\n    def __init__(self, params, plant): self.dt = plant.dt\n"
    "    def reset(self, initial_gap_m=None): pass\n    def step(self, t_s, ref_m, gap_m):\n"
    "        while True: pass\n"
)

#: what once ended in a traceback, a hang, a silent acceptance or a stray file, by kind
REPRODUCERS = [
    # files
    Case(
        "settings",
        ("run", "servo", "--quiet", "--out", "{out}", "--config", "s.toml"),
        (("s.toml", b"\xff\xfe\x00\x81"),),
    ),
    Case(
        "settings",
        ("run", "servo", "--quiet", "--out", "{out}", "--config", "s.toml"),
        (("s.toml", _nested_toml(800)),),
    ),
    Case(
        "settings",
        ("run", "servo", "--quiet", "--out", "{out}", "--config", "s.json"),
        (("s.json", b'{"a": ' * 5000 + b"1" + b"}" * 5000),),
    ),
    Case(
        "recording",
        ("calibrate", "rec.csv", "--quiet", "--out", "{out}"),
        (("rec.csv", "time_s,gap_meas_mm,current_A,voltage_V\n0,8,1,1\n".encode("utf-16")),),
    ),
    Case(
        "recording",
        ("calibrate", "rec.csv", "--quiet", "--out", "{out}"),
        (("rec.csv", b"time_s,gap_meas_mm,current_A,voltage_V\n0," + b"9" * 200_000 + b",1,1\n"),),
    ),
    Case(
        "rundir",
        ("view", "rundir", "--html", "{out}/r.html", "--no-wait", "--out", "{out}"),
        (("rundir", None), ("rundir/trace.csv", b"time_s,gap_m\n0,0.008\n1"), ("rundir/metrics.json", b"[1]")),
    ),
    Case(
        "sweepdir",
        ("sweep", "servo", "--grid", "lambda=0.2,0.3", "--set", "duration_s=0.2", "--workers", "1", "--resume", "sw"),
        (("sw", None), ("sw/plan.json", b""), ("sw/rows", None), ("sw/rows/00000.json", b"{")),
        out="sw",
    ),
    # paths
    Case("path", ("run", "servo", "--quiet", *SHORT, "--out", "afile"), (("afile", b"x"),), out="afile"),
    Case("path", ("run", "servo", "--quiet", *SHORT, "--out", "afile/sub"), (("afile", b"x"),), out="afile/sub"),
    Case("path", ("view", "servo", *SHORT, "--no-wait", "--html", "adir", "--out", "{out}"), (("adir", None),)),
    Case(
        "option",
        (
            "run",
            "regulatory",
            "--quiet",
            "--out",
            "{out}",
            "--duration",
            "0.5",
            "--set",
            "disturbance=force",
            "--set",
            "disturbance_start_s=0",
            "--set",
            "disturbance_force_N=1e308",
        ),
    ),
    # a user's code
    *[
        Case(
            "module", ("run", "servo", "--quiet", *SHORT, "--out", "{out}", "--controller", "usermod:Thing"), _module(b)
        )
        for b in ("1 / 0\n", "raise RuntimeError('x')\n", "def f(:\n", "raise KeyError('k')\n", "Thing = 3\n")
    ],
    Case("option", ("config", "--params-of", ":x")),
    Case(
        "module",
        ("run", "servo", "--quiet", *SHORT, "--out", "{out}", "--controller", "usermod:Thing"),
        _module("def Thing(params, plant):\n    raise TypeError('factory says no')\n"),
    ),
    Case(
        "module",
        ("run", "servo", "--quiet", *SHORT, "--out", "{out}", "--controller", "usermod:Thing"),
        _module(HANGING_STEP),
    ),
    *[
        Case("module", ("analyze", "--out", "{out}", "--controller", "usermod:Thing", "--json"), _module(body))
        for body in (
            "class Thing:\n    def __init__(self, params, plant): self.dt = plant.dt\n"
            "    def reset(self, initial_gap_m=None): pass\n    def step(self, t_s, ref_m, gap_m): return 1.0\n"
            "    def linear_system(self): raise RuntimeError('no linear form')\n",
            "import control\nclass Thing:\n    def __init__(self, params, plant): self.dt = plant.dt\n"
            "    def reset(self, initial_gap_m=None): pass\n    def step(self, t_s, ref_m, gap_m): return 1.0\n"
            "    def linear_system(self): return control.tf([1], [1, 1])\n",
            "class Thing:\n    def __init__(self, params, plant): self.dt = plant.dt\n"
            "    def reset(self, initial_gap_m=None): pass\n"
            "    def step(self, t_s, ref_m, gap_m): raise KeyError('k')\n",
        )
    ],
    Case(
        "module",
        ("analyze", "--out", "{out}", "--controller", "usermod:Thing", "--set", "controller_time_limit_s=0.2"),
        _module(HANGING_STEP),
    ),
    Case("option", ("run", "step", "--quiet", "--out", "{out}", *SHORT, "--set", "controller_time_limit_s=1e308")),
    # paths on file systems that take no files
    *[Case("path", ("run", "servo", "--quiet", *SHORT, "--out", out), out=out) for out in ("/proc/x", "/sys/x")],
    # numbers
    *[Case("option", ("design", "eimc", "--rate", rate)) for rate in ("0", "nan", "abc")],
    Case("option", ("design", "lqr", "--rate", "10")),
    Case("option", ("linearize", "--chain", "--rate", "0.001")),
    Case("option", ("run", "current-step", "--quiet", "--out", "{out}", "--rate", "1e-6")),
    Case("option", ("run", "servo", "--quiet", "--out", "{out}", *SHORT, "--set", "controller_time_limit_s=1e-9")),
    *[
        Case("option", ("run", "servo", "--quiet", "--out", "{out}", "--duration", d))
        for d in ("0.001", "0.01", "0.05")
    ],
    Case("option", ("analyze", "--out", "{out}", "--lambda", "1e-300")),
    # sizes
    Case("size", ("sweep", "servo", "--monte-carlo", "1000000", "--vary", "mass_kg=±5%", "--out", "{out}")),
]


@pytest.mark.parametrize("case", REPRODUCERS, ids=[c.describe()[:90] for c in REPRODUCERS])
def test_a_reproducer_ends_in_a_status_or_one_line(case, tmp_path):
    outcome = judge(case, tmp_path, limit_s=60.0)
    assert outcome.kind in ("ok", "refused"), f"{outcome.kind} (exit {outcome.code}): {outcome.stderr}"
    assert not outcome.strays


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_a_seeded_sample_of_each_kind_ends_in_a_status_or_one_line(kind, tmp_path_factory):
    seen: list[str] = []

    @settings(
        max_examples=6,
        derandomize=True,
        database=None,
        deadline=None,
        phases=[Phase.explicit, Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    @given(st.data())
    def check(data):
        case = data.draw(KINDS[kind])
        outcome = judge(case, tmp_path_factory.mktemp(kind), limit_s=60.0)
        seen.append(outcome.kind)
        assert outcome.kind in ("ok", "refused"), f"{case.describe()}: {outcome.kind}: {outcome.stderr[-600:]}"

    check()
    assert seen
