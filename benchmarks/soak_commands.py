"""A soak of the whole command surface: every kind of input a user hands over, generated.

The cases come from ``tests/support/adversarial.py`` (option text, settings files, recordings,
run directories, sweep directories, paths, a user's modules, sizes), drawn by hypothesis from a
fixed seed, and each runs in-process in an empty directory of its own inside a worker process;
a case that does not end within the limit is a hang, and its worker is replaced.  The table counts
each kind's outcomes: ok, refused (exit 2, one line), traceback, hang, stray (a file outside
``--out``).  Anything but ok and refused is a failure of the product, printed with its case.

Run: ``python -m benchmarks.soak_commands [--cases N] [--seed S] [--workers W] [--kinds a,b]``
(N cases of every kind).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import tempfile
import time
from collections import Counter
from pathlib import Path

from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st

from benchmarks.common import machine
from tests.support.adversarial import KINDS, OUTCOMES, Case, judge

#: a case's limit in the worker [s]; the parent allows this much more before it kills the worker
LIMIT_S = 60.0
MARGIN_S = 15.0


def draw_cases(kind: str, n: int, sweep_seed: int) -> list[Case]:
    """Up to ``n`` distinct cases of ``kind``, the same for the same seed (fewer if the space is smaller)."""
    cases: list[Case] = []

    @seed(sweep_seed)
    @settings(
        max_examples=n,
        database=None,
        deadline=None,
        phases=[Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    @given(st.data())
    def collect(data):
        cases.append(data.draw(KINDS[kind]))

    collect()
    return cases[:n]


def _worker(connection) -> None:
    with tempfile.TemporaryDirectory(prefix="soak-") as root:
        index = 0
        while True:
            try:
                case = connection.recv()
            except EOFError:  # the soak is gone: so is its worker
                return
            if case is None:
                return
            index += 1
            outcome = judge(case, Path(root) / str(index), limit_s=LIMIT_S)
            connection.send((outcome.kind, outcome.stderr[-400:], outcome.strays))


class _Worker:
    def __init__(self) -> None:
        self.connection, child = mp.Pipe()
        # not a daemon: a case may start processes of its own (a resumed sweep's workers); the
        # worker ends when its pipe closes, and a hung one is killed
        self.process = mp.get_context("spawn").Process(target=_worker, args=(child,), daemon=False)
        self.process.start()

    def run(self, case: Case) -> tuple[str, str, list[str]]:
        self.connection.send(case)
        if self.connection.poll(LIMIT_S + MARGIN_S):
            return self.connection.recv()
        self.process.kill()
        self.process.join()
        return "hang", "the worker did not answer; killed", []

    def close(self) -> None:
        if self.process.is_alive():
            self.connection.send(None)
            self.process.join(timeout=10)
            self.process.kill()


def soak(cases: int, sweep_seed: int, workers: int, kinds: list[str]) -> dict:
    from concurrent.futures import ThreadPoolExecutor

    start = time.perf_counter()
    table: dict[str, Counter] = {}
    distinct: dict[str, int] = {}
    failures: list[tuple[str, str, str]] = []
    for kind in kinds:
        drawn = draw_cases(kind, cases, sweep_seed)
        pool = [_Worker() for _ in range(workers)]
        counts: Counter = Counter()

        def run(job: tuple[int, Case], pool=pool) -> tuple[Case, tuple[str, str, list[str]]]:
            index, case = job
            worker = pool[index % len(pool)]
            result = worker.run(case)
            if result[0] == "hang":
                pool[index % len(pool)] = _Worker()
            return case, result

        # one thread per worker, each feeding its own worker in turn
        with ThreadPoolExecutor(max_workers=workers) as threads:
            lanes = [[(i, c) for i, c in enumerate(drawn) if i % workers == lane] for lane in range(workers)]
            for lane_results in threads.map(lambda lane: [run(job) for job in lane], lanes):
                for case, (outcome, stderr, strays) in lane_results:
                    counts[outcome] += 1
                    if outcome not in ("ok", "refused"):
                        failures.append((case.describe()[:200], outcome, (stderr or ", ".join(strays))[-300:]))
        for worker in pool:
            worker.close()
        table[kind] = counts
        distinct[kind] = len({(case.argv, case.files) for case in drawn})
        print(f"  {kind}: {len(drawn)} cases ({distinct[kind]} distinct), {dict(counts)}", flush=True)
    return {
        "machine": machine(),
        "wall_s": time.perf_counter() - start,
        "table": table,
        "distinct": distinct,
        "failures": failures,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=5000, help="cases of every kind")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--kinds", default=",".join(KINDS), help="comma-separated: " + ", ".join(KINDS))
    args = parser.parse_args()
    result = soak(args.cases, args.seed, args.workers, args.kinds.split(","))
    print(f"machine: {result['machine']}; {result['wall_s']:.0f} s")
    print("| kind | cases | distinct | " + " | ".join(OUTCOMES) + " |")
    print("|---|---|---|" + "---|" * len(OUTCOMES))
    for kind, counts in result["table"].items():
        cells = " | ".join(str(counts.get(o, 0)) for o in OUTCOMES)
        print(f"| {kind} | {sum(counts.values())} | {result['distinct'][kind]} | {cells} |")
    for failure in result["failures"][:30]:
        print("  FAILURE", *failure)
    return 1 if result["failures"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
