"""Start-up of the ``maglev`` command: ``maglev --help`` and ``maglev list`` (target: about 0.3 s).

Each command runs as a fresh process, interleaved with a bare ``python -c pass`` so that the
ratio to the interpreter's own start is measured in one run on a shared machine.
Run: ``python -m benchmarks.bench_startup``.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time

from benchmarks.common import machine

COMMANDS = {
    "python -c pass": [sys.executable, "-c", "pass"],
    "maglev --help": [sys.executable, "-m", "maglev", "--help"],
    "maglev list": [sys.executable, "-m", "maglev", "list"],
}


def wall_s(argv: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main(repeats: int = 11) -> dict:
    times: dict[str, list[float]] = {name: [] for name in COMMANDS}
    for _ in range(repeats + 1):  # the first round warms the file cache and is dropped
        for name, argv in COMMANDS.items():
            times[name].append(wall_s(argv))
    result = {name: statistics.median(values[1:]) for name, values in times.items()}
    print(f"machine: {machine()}")
    for name, seconds in result.items():
        print(f"  {name:<16}{seconds * 1e3:7.0f} ms  ({seconds / result['python -c pass']:.1f}× the bare interpreter)")
    return result


if __name__ == "__main__":
    main()
