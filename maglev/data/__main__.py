"""Make ``maglev/data/example-recording.csv`` again: ``python -m maglev.data``.

It runs ``maglev.data.EXAMPLE_COMMAND`` (the twin, seeded: the same file every time on the same
MuJoCo), keeps the columns a rig records, the measured current under ``current_A`` as a rig's
ADC gives it, rounded as ``maglev.data``'s docstring says, and writes the file atomically.
"""

from __future__ import annotations

import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

import pandas as pd

from maglev.data import EXAMPLE_COMMAND, example_recording

#: column → (the trace's column, decimals)
COLUMNS = {
    "time_s": ("time_s", 6),
    "gap_meas_mm": ("gap_meas_mm", 6),
    "current_A": ("current_meas_A", 6),
    "voltage_V": ("voltage_V", 5),
    "current_cmd_A": ("current_cmd_A", 6),
    "ref_mm": ("ref_mm", 6),
}


def main() -> int:
    target = example_recording()
    with tempfile.TemporaryDirectory() as workdir:
        out = Path(workdir) / "run"
        args = shlex.split(EXAMPLE_COMMAND)[1:]
        made = subprocess.run(
            [sys.executable, "-m", "maglev", *args, "--quiet", "--out", str(out)], capture_output=True, text=True
        )
        if made.returncode:
            print(made.stderr, file=sys.stderr)
            return made.returncode
        trace = pd.read_csv(out / "trace.csv")
    table = pd.DataFrame({name: trace[source].round(decimals) for name, (source, decimals) in COLUMNS.items()})
    staged = target.with_name(f".{target.name}.tmp")
    table.to_csv(staged, index=False)
    staged.replace(target)
    print(f"wrote {target} ({len(table)} samples)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
