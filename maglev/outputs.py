"""Every file the application writes, where it goes, and reading a run back.

Where: a command's outputs go into one directory, ``--out DIR`` or by default a fresh
``runs/<command>/<UTC time>/`` with ``runs/<command>/latest`` pointing at the newest; a
non-empty ``--out`` needs ``--force``; a file, a path under a file or a missing parent is a
one-line ConfigError.  :class:`OutputDir` stages the whole directory and renames it into place
at the end, so a failed or interrupted command leaves nothing.

Every file is written to a temporary name beside it, then renamed, so an interrupted run
leaves either the complete file or none (os.replace is atomic on POSIX within one file
system).  A run's directory holds ``trace.csv`` (one row per control sample, the unit in each
column's name), ``metrics.json`` (its configuration, metrics and outcome) and ``figure.png``;
:func:`load_run` reads the first two back.
"""

from __future__ import annotations

import datetime
import io
import json
import os
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from maglev.sim.errors import ConfigError


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """``path`` holds ``data`` whole, or its old content: never a part.

    The bytes go into an unnamed file in the target's directory (Linux's ``O_TMPFILE``), which
    is given a hidden name only to be renamed over ``path``: a process killed while writing
    (even by SIGKILL) leaves nothing behind.  Where the file system has no unnamed files, a
    hidden temporary file, removed on any exception, takes its place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd = os.open(path.parent, os.O_TMPFILE | os.O_WRONLY, 0o666)  # the umask applies, as to any new file
    except (AttributeError, OSError):  # no O_TMPFILE here, or not on this file system
        _write_named_temporary(path, data)
        return
    try:
        with os.fdopen(fd, "wb", closefd=False) as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        tmp = path.parent / f".{path.name}.{os.getpid()}.{os.urandom(4).hex()}.tmp"
        directory = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY)
        try:  # linkat(…, AT_SYMLINK_FOLLOW) through /proc: a plain link() would not follow it
            os.link(f"/proc/self/fd/{fd}", tmp.name, dst_dir_fd=directory, follow_symlinks=True)
        except OSError:  # no /proc to name it by
            _write_named_temporary(path, data)
            return
        finally:
            os.close(directory)
        try:
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    finally:
        os.close(fd)


def _write_named_temporary(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; an output should be as any new file
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text_atomic(path: Path, text: str) -> None:
    write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: Path, obj) -> None:
    write_text_atomic(path, json.dumps(obj, indent=2, allow_nan=False, default=_jsonable) + "\n")


def write_csv_atomic(path: Path, columns: Mapping[str, np.ndarray], fmt: str = "%.9g") -> None:
    """One header line of column names, then one row per sample."""
    names = list(columns)
    table = np.column_stack([np.asarray(columns[n], dtype=float) for n in names]) if names else np.empty((0, 0))
    buffer = io.StringIO()
    np.savetxt(buffer, table, fmt=fmt, delimiter=",", header=",".join(names), comments="")
    write_text_atomic(path, buffer.getvalue())


def save_figure_atomic(fig, path: Path, **kwargs) -> None:
    buffer = io.BytesIO()
    fig.savefig(buffer, format=Path(path).suffix.lstrip(".") or "png", **kwargs)
    write_bytes_atomic(path, buffer.getvalue())


def _jsonable(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if hasattr(value, "value"):  # enums
        return value.value
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


# ---- one run ---------------------------------------------------------------------------------
#: trace.csv's numbers: 17 significant digits, which every float64 needs to be read back exactly
LOSSLESS_FORMAT = "%.17g"
#: trace.csv's columns: (name, trace column, scale); error_mm is r − x_b
CSV_COLUMNS = (
    ("time_s", "time_s", 1.0),
    ("ref_mm", "ref_m", 1e3),
    ("gap_mm", "gap_m", 1e3),
    ("gap_meas_mm", "gap_meas_m", 1e3),
    ("error_mm", None, 1e3),
    ("velocity_mm_s", "velocity_m_s", 1e3),
    ("current_A", "current_A", 1.0),
    ("current_meas_A", "current_meas_A", 1.0),
    ("current_cmd_A", "current_cmd_A", 1.0),
    ("voltage_V", "voltage_V", 1.0),
)


def trace_table(result) -> dict[str, np.ndarray]:
    """The trace in trace.csv's units (mm where the paper uses mm)."""
    out = {}
    for name, column, scale in CSV_COLUMNS:
        out[name] = (result.error_m if column is None else result.trace[column]) * scale
    if "fault" in result.trace.columns:
        out["fault"] = result.trace["fault"]
    return out


def write_run(result, out_dir: Path, metrics: dict, extra: dict | None = None) -> None:
    """trace.csv and metrics.json in ``out_dir``."""
    out_dir = Path(out_dir)
    write_csv_atomic(out_dir / "trace.csv", trace_table(result), fmt=LOSSLESS_FORMAT)
    payload = {"config": result.config.as_dict(), "metrics": metrics} | result.summary() | (extra or {})
    write_json_atomic(out_dir / "metrics.json", payload)


def load_run(run_dir: Path):
    """A run written by :func:`write_run`, read back as a ``sim.runner.RunResult`` (SI units)."""
    from maglev.sim.config import validated
    from maglev.sim.errors import ConfigError
    from maglev.sim.loop import Outcome, Trace
    from maglev.sim.runner import RunResult, reference_m
    from maglev.sim.status import RunStatus

    run_dir = Path(run_dir)
    try:
        payload = json.loads((run_dir / "metrics.json").read_text())
        table = np.genfromtxt(run_dir / "trace.csv", delimiter=",", names=True)
    except (OSError, ValueError) as error:
        raise ConfigError(f"run directory {str(run_dir)!r}: not a run ({error})") from None
    config = validated(payload["config"])
    columns = {}
    for name, column, scale in CSV_COLUMNS:
        if column is not None:
            columns[column] = np.atleast_1d(table[name]) / scale
    trace = Trace(columns)
    outcome = Outcome(
        RunStatus(payload["status"]),
        payload["t_end_s"],
        payload.get("message", ""),
        payload.get("last_good_state", {}),
    )
    from maglev.sim.fields import nominal_params

    _, target = reference_m(config, nominal_params().travel_m)
    return RunResult(
        config,
        trace,
        outcome,
        payload.get("wall_time_s", 0.0),
        nominal_params().voltage_limit_V,
        target,
        payload.get("controller_label", config.controller),
    )


# ---- a scenario ------------------------------------------------------------------------------
def write_scenario_run(
    scenario, variant, result, metrics, run_dir: Path, single: bool, extra: dict | None = None, figure: bool = True
) -> None:
    """One variant's trace, metrics and (``figure``) figure; ``extra`` adds top-level keys to metrics.json."""
    write_run(result, run_dir, metrics, {"scenario": scenario.name, "variant": variant.label} | (extra or {}))
    if not figure:
        return
    from maglev.figures import scenario_figure

    title = scenario.title if single else f"{scenario.title} — {variant.label}"
    save_figure_atomic(scenario_figure(title, [(variant, result, metrics)]), Path(run_dir) / "figure.png", dpi=110)


def write_scenario_summary(outcome, out_dir: Path) -> None:
    """The combined metrics.json and figure.png of a scenario with several variants."""
    from maglev.figures import scenario_figure

    fig = scenario_figure(outcome.scenario.title, outcome.runs)
    save_figure_atomic(fig, Path(out_dir) / "figure.png", dpi=110)
    write_json_atomic(Path(out_dir) / "metrics.json", outcome.metrics_payload())


# ---- a sweep ---------------------------------------------------------------------------------
def write_rows(rows: list[dict], out_dir, stem: str = "sweep") -> None:
    """``sweep.csv`` and ``sweep.parquet``."""
    import pandas as pd

    frame = pd.DataFrame(rows).drop(columns=["traceback"], errors="ignore")
    out_dir = Path(out_dir)
    write_text_atomic(out_dir / f"{stem}.csv", frame.to_csv(index=False))
    buffer = io.BytesIO()
    frame.to_parquet(buffer, index=False)
    write_bytes_atomic(out_dir / f"{stem}.parquet", buffer.getvalue())


# ---- where outputs go ------------------------------------------------------------------------
#: default outputs go under here (ignored by git)
RUNS_DIR = Path("runs")


def check_out_path(path: Path, force: bool = False, option: str = "--out", force_hint: str = "--force") -> None:
    """An explicit output directory: new, or an empty directory, or (``force``) any directory;
    never a file, a path under a file, or under a directory that does not exist.  A ConfigError
    naming ``option`` and the path otherwise."""
    shown = f"{option} {str(path)!r}"
    for ancestor in reversed(path.parents):
        if ancestor.exists() and not ancestor.is_dir():
            raise ConfigError(f"{shown}: {str(ancestor)!r} is a file, not a directory: choose a directory's path")
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{shown} is a file: an output is a directory; choose a new or an empty one")
    if not path.parent.is_dir():
        raise ConfigError(f"{shown}: its parent directory {str(path.parent)!r} does not exist: create it first")
    if path.is_dir() and any(path.iterdir()) and not force:
        raise ConfigError(f"{shown} exists and is not empty: choose another or pass {force_hint}")
    _check_writable(path.parent, shown)


def _check_writable(directory: Path, shown: str) -> None:
    """Create and remove a directory in ``directory`` (the staging directory goes there): the
    one test that a file system will take our files (permissions, read-only mounts, ``/proc``)."""
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".maglev-probe-", dir=directory))
    except OSError as error:
        reason = f"cannot write in {str(directory)!r} ({error.strerror})"
        raise ConfigError(f"{shown}: {reason}: choose a writable place") from None


def check_file_path(path: Path, option: str) -> Path:
    """A file a user named for an output (``--html FILE``): not a directory, in a directory that
    exists.  A ConfigError naming ``option`` and the path otherwise."""
    shown = f"{option} {str(path)!r}"
    for ancestor in reversed(path.parents):
        if ancestor.exists() and not ancestor.is_dir():
            raise ConfigError(f"{shown}: {str(ancestor)!r} is a file, not a directory")
    if path.is_dir():
        raise ConfigError(f"{shown} is a directory: name a file in it (for example {str(path / 'replay.html')!r})")
    if not path.parent.is_dir():
        raise ConfigError(f"{shown}: its directory {str(path.parent)!r} does not exist: create it first")
    _check_writable(path.parent, shown)
    return path


def _default_dir(kind: str) -> Path:
    """A fresh ``runs/<kind>/<UTC time>/`` (a ``-2``, ``-3``… suffix if two start in the same second)."""
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H-%M-%SZ")
    path = RUNS_DIR / kind / stamp
    n = 2
    while path.exists():
        path = RUNS_DIR / kind / f"{stamp}-{n}"
        n += 1
    return path


def fresh_out_dir(kind: str, out: Path | str | None, force: bool = False) -> Path:
    """Where a command's outputs go, for a command that writes into it directly (its files
    one by one, each atomic): ``out`` as :func:`check_out_path` allows it, or by default a
    fresh ``runs/<kind>/<UTC time>/``, so running the same command twice loses nothing.
    :func:`mark_latest` then points ``runs/<kind>/latest`` at it.  :class:`OutputDir` is the
    all-or-nothing form."""
    if out is not None:
        path = Path(out)
        check_out_path(path, force)
        return path
    return _default_dir(kind)


def mark_latest(path: Path) -> None:
    """``<parent>/latest`` → ``path``, for a default output directory (replaced atomically)."""
    path = Path(path)
    if path.parent.parent != RUNS_DIR or not path.is_dir():
        return
    link = path.parent / "latest"
    tmp = path.parent / f".latest.{os.getpid()}"
    tmp.unlink(missing_ok=True)
    tmp.symlink_to(path.name)
    os.replace(tmp, link)


class OutputDir:
    """A command's output directory, written all or nothing.

    ``OutputDir.claim(kind, out, force=...)`` checks the place (:func:`check_out_path`: a
    ConfigError before any work) and picks it: ``out``, or a fresh ``runs/<kind>/<UTC time>/``.
    Inside ``with output as staging:`` every file goes into ``staging``, a hidden directory
    beside the final one (one file system, so the final rename is atomic); on a clean exit it
    is renamed into place and, for a default directory, ``runs/<kind>/latest`` points at it; on
    any exception (Ctrl-C included) the staging directory is removed and the final one is
    untouched.  With ``force`` into a directory that holds files already, each staged file
    replaces its namesake there (atomically, one by one) and every other file stays: ``--force``
    overwrites what the command writes, never what it does not (``maglev report --out docs``
    beside the project's other documents).
    """

    def __init__(self, path: Path, default: bool, force: bool):
        self.path, self.default, self.force = Path(path), default, force
        self.staging = self.path.parent / f".{self.path.name}.staging-{os.getpid()}"

    @classmethod
    def claim(
        cls,
        kind: str,
        out: Path | str | None = None,
        *,
        force: bool = False,
        option: str = "--out",
        force_hint: str = "--force",
    ) -> OutputDir:
        if out is None:
            return cls(_default_dir(kind), default=True, force=False)
        path = Path(out)
        check_out_path(path, force, option, force_hint)
        return cls(path, default=False, force=force)

    def __enter__(self) -> Path:
        self.staging.parent.mkdir(parents=True, exist_ok=True)
        if self.staging.exists():
            shutil.rmtree(self.staging)
        self.staging.mkdir()
        return self.staging

    def __exit__(self, kind, error, tb) -> None:
        if kind is None:
            self._commit()
        else:
            shutil.rmtree(self.staging, ignore_errors=True)

    def _commit(self) -> None:
        if self.path.is_dir() and any(self.path.iterdir()):  # allowed by force: merge, file by file
            for staged in sorted(p for p in self.staging.rglob("*") if not p.is_dir()):
                target = self.path / staged.relative_to(self.staging)
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(staged, target)
            shutil.rmtree(self.staging, ignore_errors=True)
        else:
            if self.path.exists():  # an empty directory
                self.path.rmdir()
            os.replace(self.staging, self.path)
        if self.default:
            mark_latest(self.path)
