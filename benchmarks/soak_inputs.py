"""A soak of the input space: random run settings, valid and invalid, through the command's path.

Each case draws a scenario, a controller and a random subset of every run setting and of the
controller's own parameters, as the text ``--set key=value`` gives them: values inside and
outside their declared ranges, of the wrong type, non-finite, unknown keys.  Each must end in
a named error (a ConfigError: the command's exit 2, one line naming the setting) or in a run
with a status, never in any other exception, a hang, or a NaN in the trace of a run whose
status is ok.  Most cases call what ``maglev run`` calls, without writing files; every 50th
runs the command itself, in-process, outputs and all.

Run: ``python -m benchmarks.soak_inputs [--cases N] [--seed S] [--workers W]``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import signal
import tempfile
import time
import typing
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from benchmarks.common import machine

#: the longest simulated run a case may ask for [s]: the soak is about inputs, not endurance
MAX_CASE_DURATION_S = 0.6
#: a case that takes longer than this is a hang [s]
HANG_S = 60.0


def _text_values(rng: np.random.Generator, field, default) -> list[str]:
    """Candidate texts for one setting: mostly plausible (near the default, a declared choice),
    a quarter of the time out of range, of the wrong type or non-finite."""
    annotation = field.annotation
    args = typing.get_args(annotation)
    literals = [a for a in args if isinstance(a, str)] if typing.get_origin(annotation) is typing.Literal else []
    base = default if isinstance(default, (int, float)) and not isinstance(default, bool) and default else 1.0
    if literals:
        good, bad = literals, ["bogus", ""]
    elif annotation is bool:
        good, bad = ["true", "false", "yes", "0"], ["maybe", "2"]
    elif annotation is int:
        good, bad = [str(int(rng.integers(0, 10**6)))], ["1.5", "x", "-1"]
    elif annotation is str:
        good, bad = ["eimc", "piv", "lqr", "imc"], ["nosuch", "os:system", "twin:Plant", "maglev.sim.config:RunConfig"]
    else:
        good = [repr(base * rng.uniform(0.5, 1.5)), repr(base * rng.uniform(0.0, 2.0))]
        bad = [repr(-abs(base)), "0", "nan", "inf", "-inf", "1e300", "abc", "none"]
    return [str(rng.choice(bad))] if rng.random() < 0.25 else good


def draw_case(rng: np.random.Generator) -> tuple[str, dict[str, str]]:
    """(scenario, overrides as text) for one case."""
    from maglev.scenarios.registry import SCENARIOS
    from maglev.sim import registry
    from maglev.sim.config import RunConfig

    scenario = str(rng.choice(list(SCENARIOS)))
    fields = dict(RunConfig.model_fields)
    fields.pop("controller_params")
    overrides: dict[str, str] = {}
    if rng.random() < 0.7:
        overrides["controller"] = str(rng.choice([*registry.BUILTIN, *registry.BUILTIN, "nosuch", "twin:Plant"]))
    for name in rng.choice(list(fields), size=int(rng.integers(0, 8)), replace=False):
        overrides[str(name)] = str(rng.choice(_text_values(rng, fields[name], fields[name].default)))
    controller = overrides.get("controller", "eimc")
    if controller in registry.BUILTIN and rng.random() < 0.5:
        params = registry.resolve(controller).params.model_fields
        for key in rng.choice(list(params), size=int(rng.integers(1, 3)), replace=False):
            overrides[f"controller.{key}"] = str(rng.choice(_text_values(rng, params[key], params[key].default)))
    if rng.random() < 0.05:
        overrides["colour"] = "red"
    # keep the runs short: a long one is a valid input, but the soak is about the input space
    duration = overrides.get("duration_s")
    if duration is None or _number(duration) is None or _number(duration) > MAX_CASE_DURATION_S:
        overrides["duration_s"] = f"{rng.uniform(0.05, MAX_CASE_DURATION_S):.3f}"
    overrides.pop("force", None)
    return scenario, overrides


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def run_case(seed: int, index: int) -> dict:
    """One case: its outcome kind (``rejected``, a status, or ``failure``) and what happened."""
    from maglev.cli import main
    from maglev.outputs import load_run
    from maglev.scenarios.registry import get
    from maglev.scenarios.scenario import run_scenario
    from maglev.sim.errors import ConfigError

    rng = np.random.default_rng([seed, index])
    scenario, overrides = draw_case(rng)

    def hang(number, frame):
        raise TimeoutError(f"case {index} took longer than {HANG_S:g} s")

    signal.signal(signal.SIGALRM, hang)
    signal.alarm(int(HANG_S))
    try:
        if index % 50 == 0:
            return _through_the_command(main, load_run, scenario, overrides)
        try:
            outcome = run_scenario(get(scenario), overrides, progress=False)
        except ConfigError as error:
            return {"kind": "rejected", "error": str(error)[:200]}
        for _, result, metrics in outcome.runs:
            bad = _bad_ok_run(result, metrics)
            if bad:
                return {"kind": "failure", "case": [scenario, overrides], "error": bad}
        return {"kind": outcome.runs[0][1].outcome.status.value}
    except Exception as error:  # anything but a ConfigError is a failure of the product
        return {"kind": "failure", "case": [scenario, overrides], "error": f"{type(error).__name__}: {error}"}
    finally:
        signal.alarm(0)


def _through_the_command(main, load_run, scenario: str, overrides: dict[str, str]) -> dict:
    """The case as ``maglev run SCENARIO --set key=value …``, in-process, outputs written."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out"
        argv = ["run", scenario, "--quiet", "--out", str(out)]
        for key, value in overrides.items():
            argv += ["--set", f"{key}={value}"]
        err = io.StringIO()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
            code = main(argv)
        text = err.getvalue()
        if code == 2:
            ok = text.count("\n") == 1 and "Traceback" not in text
            return {"kind": "rejected"} if ok else {"kind": "failure", "error": f"exit 2 with: {text[:300]}"}
        if code != 0:
            return {"kind": "failure", "error": f"exit {code}: {text[:300]}"}
        first = out if (out / "trace.csv").exists() else next(p.parent for p in out.glob("*/trace.csv"))
        result = load_run(first)
        bad = _bad_ok_run(result, json.loads((first / "metrics.json").read_text()))
        return {"kind": "failure", "error": bad} if bad else {"kind": result.outcome.status.value}


def _bad_ok_run(result, metrics) -> str:
    """What is wrong with a run's outputs: a NaN in the trace of an ok run, or in its metrics."""
    if result.outcome.status.ok:
        for name, column in result.trace.columns.items():
            if not np.all(np.isfinite(column)):
                return f"NaN in {name} of an ok run"
    try:
        json.dumps(metrics, allow_nan=False)
    except ValueError:
        return "NaN in the metrics"
    return ""


def main(cases: int = 10_000, seed: int = 0, workers: int = 2) -> dict:
    start = time.perf_counter()
    kinds: Counter = Counter()
    failures = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for index, outcome in enumerate(pool.map(run_case, [seed] * cases, range(cases), chunksize=25)):
            kinds[outcome["kind"]] += 1
            if outcome["kind"] == "failure":
                failures.append(outcome)
            if index % 1000 == 999:
                print(f"  {index + 1} cases, {dict(kinds)}", flush=True)
    wall = time.perf_counter() - start
    result = {
        "machine": machine(),
        "cases": cases,
        "seed": seed,
        "wall_s": wall,
        "kinds": dict(kinds),
        "failures": failures[:20],
    }
    print(f"machine: {result['machine']}")
    print(f"{cases} cases in {wall:.0f} s: {dict(kinds)}")
    for failure in failures[:20]:
        print(f"  FAILURE {failure}")
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    outcome = main(args.cases, args.seed, args.workers)
    raise SystemExit(1 if outcome["kinds"].get("failure") else 0)
