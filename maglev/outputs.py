"""Every file the application writes, where it goes, and reading a run back.

Where (the one output policy, :class:`OutputDir`, for every command): a command's outputs go
into one directory, ``--out DIR`` (``out_dir=`` in Python) or by default a fresh
``runs/<command>/<scenario>/<UTC time>/`` (:func:`default_dir`, the names slugged), with a
``latest`` link beside the newest.  A non-empty ``--out`` needs ``--force``; a file, a path
under a file, a missing parent or a link that leads nowhere is one FieldError before any work.
The directory is staged and renamed into place at the end by one ``rename`` that refuses a
filled target, so a failed or interrupted command leaves nothing and two never merge; a
command whose files must survive a kill (a sweep) claims it at the start and writes file by
file (``per_file=True``).

Every file is written to a temporary name beside it, then renamed, so an interrupted run
leaves either the complete file or none (os.replace is atomic on POSIX within one file
system).  A run's directory holds ``trace.csv`` (one row per control sample, the unit in each
column's name), ``metrics.json`` (its configuration, metrics and outcome) and ``figure.png``;
:func:`load_run` reads the first two back.
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import io
import json
import math
import os
import re
import shutil
import tempfile
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from maglev.request import FieldError, as_path, literal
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
    """``obj`` as JSON: a number that is not finite (NaN, ±∞: JSON has none) is ``null``, "no
    value"; a complex number, or anything else JSON cannot hold, is a ConfigError naming where
    it is (a user's scenario whose metrics hold one), never a half-written file."""
    write_text_atomic(path, json.dumps(_plain(obj, ()), indent=2, allow_nan=False) + "\n")


def _plain(value, where: tuple):
    """``value`` made of JSON's types (see :func:`write_json_atomic`); ``where``: its keys, for the error."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v, (*where, k)) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v, (*where, i)) for i, v in enumerate(value)]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist(), where)
    if value is None or isinstance(value, (str, bool)):
        return value
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if hasattr(value, "value") and isinstance(value.value, (str, int)):  # enums
        return value.value
    shown = "".join(f"[{k!r}]" for k in where) or "the value"
    kind = "a complex number" if isinstance(value, (complex, np.complexfloating)) else type(value).__name__
    raise ConfigError(f"{shown} = {value!r} is {kind}: what is written to JSON must be a real number or text")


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
    """A run written by :func:`write_run`, read back as a ``sim.runner.RunResult`` (SI units).
    A directory that is not one (a ``metrics.json`` that is not a table with a ``config`` table
    and a known ``status``, a ``trace.csv`` without every column or any row) is one ConfigError
    naming the file and what is wrong."""
    from maglev.sim.config import validated
    from maglev.sim.fields import nominal_params
    from maglev.sim.loop import Outcome, Trace
    from maglev.sim.runner import RunResult, reference_m
    from maglev.sim.status import RunStatus

    run_dir = as_path(run_dir, "run_dir")

    def refuse(file: str, what: str) -> ConfigError:
        return ConfigError(f"run directory {str(run_dir)!r}: {file} {what}: not a run written by maglev run")

    try:
        payload = json.loads((run_dir / "metrics.json").read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as error:
        raise refuse("metrics.json", f"cannot be read as JSON ({error})") from None
    if not isinstance(payload, dict) or not isinstance(payload.get("config"), dict):
        raise refuse("metrics.json", "must be a table with a 'config' table")
    statuses = {s.value for s in RunStatus}
    if payload.get("status") not in statuses:
        raise refuse("metrics.json", f"has status {payload.get('status')!r}, not one of {', '.join(sorted(statuses))}")
    t_end = payload.get("t_end_s")
    if isinstance(t_end, bool) or not isinstance(t_end, (int, float)):
        raise refuse("metrics.json", f"has t_end_s {t_end!r}, not a number of seconds")
    config = validated(payload["config"])
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # an empty file's warning: refused below, in one line
            table = np.genfromtxt(run_dir / "trace.csv", delimiter=",", names=True)
    except (OSError, ValueError, IndexError) as error:  # IndexError: NumPy's on an empty file
        raise refuse("trace.csv", f"cannot be read ({error})") from None
    names = table.dtype.names or ()
    missing = [name for name, column, _ in CSV_COLUMNS if column is not None and name not in names]
    if missing:
        raise refuse("trace.csv", f"lacks the column(s) {', '.join(missing)}")
    if table.size == 0:
        raise refuse("trace.csv", "has no rows")
    columns = {}
    for name, column, scale in CSV_COLUMNS:
        if column is not None:
            columns[column] = np.atleast_1d(table[name]).astype(float) / scale
    trace = Trace(columns)
    last_good = payload.get("last_good_state", {})
    outcome = Outcome(
        RunStatus(payload["status"]),
        float(t_end),
        str(payload.get("message", "")),
        last_good if isinstance(last_good, dict) else {},
    )
    _, target = reference_m(config, nominal_params().travel_m)
    wall = payload.get("wall_time_s", 0.0)
    return RunResult(
        config,
        trace,
        outcome,
        float(wall) if isinstance(wall, (int, float)) else 0.0,
        nominal_params().voltage_limit_V,
        target,
        str(payload.get("controller_label", config.controller)),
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

#: what a write that the file system refuses is called, by errno: a one-line ConfigError, not our bug
_FULL = {errno.ENOSPC: "the file system is full", errno.EDQUOT: "the disk quota is used up", errno.EROFS: "read-only"}


def slug(name: str) -> str:
    """``name`` as one path component: letters, digits, ``.``, ``_`` and ``-`` kept, every other run
    of characters one ``-``, no leading dot (a scenario named ``../../x`` is ``x``)."""
    text = re.sub(r"[^A-Za-z0-9._-]+", "-", str(name)).strip(".-")[:64]
    return text or "unnamed"


def check_out_path(path: Path, force: bool = False) -> Path:
    """An explicit output directory: new, or an empty directory, or (``force``) any directory;
    never a file, a path under a file, or under a directory that does not exist; a symbolic link
    is followed to a directory, and one that leads nowhere (dangling, a loop) is refused.  The
    path to write (the link's target), or a :class:`~maglev.request.FieldError` of the field
    ``out_dir`` (``--out`` on the command line)."""
    given = str(path)
    path = Path(path)

    def refuse(detail: str) -> FieldError:
        return FieldError("out_dir", detail, given)

    if path.name in ("", ".", ".."):  # "." or "dir/..": its own name, so that a staging directory goes beside it
        path = Path(os.path.abspath(path))
    if path.is_symlink():
        try:
            target = path.resolve(strict=True)
        except (OSError, RuntimeError):
            raise refuse("is a symbolic link that leads nowhere (dangling, or a loop): give a directory") from None
        if not target.is_dir():
            raise refuse("is a link to a file, not to a directory: give a directory")
        path = target
    _check_place(path, refuse)
    if path.exists() and not path.is_dir():
        raise refuse("is a file: an output is a directory; choose a new or an empty one")
    if path.is_dir() and any(path.iterdir()) and not force:
        raise refuse("exists and is not empty: choose another, or pass {force=True} to write into it")
    return path


def check_file_path(path: Path, field: str, force: bool = False) -> Path:
    """A file a user named for an output (``html``, ``--html FILE``): not a directory, in a
    directory that exists and takes files, and new unless ``force`` (as a directory must be
    new or empty).  The path, or a :class:`~maglev.request.FieldError` of ``field``."""
    given = str(path)

    def refuse(detail: str) -> FieldError:
        return FieldError(field, detail, given)

    _check_place(path, refuse)
    if path.is_dir():
        example = literal(repr(str(path / "replay.html")))
        raise refuse(f"is a directory: name a file in it (for example {example})")
    if path.exists() and not force:
        raise refuse("exists: choose another name, or pass {force=True} to replace it")
    return path


def _check_place(path: Path, refuse: Callable[[str], FieldError]) -> None:
    """Where ``path`` goes: no file among its parents, its directory there and taking files
    (a directory made and removed in it: permissions, read-only mounts, ``/proc``); else
    ``refuse(what is wrong)``.  The paths go into the detail as a user's text (``literal``)."""
    for ancestor in reversed(path.parents):
        if ancestor.exists() and not ancestor.is_dir():
            raise refuse(f"{literal(repr(str(ancestor)))} is a file, not a directory: choose a directory's path")
    directory = literal(repr(str(path.parent)))
    if not path.parent.is_dir():
        raise refuse(f"its directory {directory} does not exist: create it first")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".maglev-probe-", dir=path.parent))
    except OSError as error:
        raise refuse(f"cannot write in {directory} ({error.strerror}): choose a writable place") from None


def default_dir(command: str, scenario: str | None = None) -> Path:
    """A fresh ``runs/<command>/<scenario>/<UTC time>/`` (no ``<scenario>/`` for a command of no
    scenario; a ``-2``, ``-3``… suffix if two start in the same second); both names slugged."""
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H-%M-%SZ")
    parent = RUNS_DIR / slug(command) / slug(scenario) if scenario is not None else RUNS_DIR / slug(command)
    path, n = parent / stamp, 2
    while path.exists():
        path = parent / f"{stamp}-{n}"
        n += 1
    return path


def mark_latest(path: Path) -> None:
    """``<parent>/latest`` → ``path``, for a default output directory (replaced atomically)."""
    path = Path(path)
    if RUNS_DIR not in path.parents or not path.is_dir():
        return
    link = path.parent / "latest"
    tmp = path.parent / f".latest.{os.getpid()}.{os.urandom(4).hex()}"
    tmp.symlink_to(path.name)
    os.replace(tmp, link)


class OutputDir:
    """A command's output directory: the one output policy of every command.

    ``OutputDir.claim(command, out, scenario=..., force=...)`` checks the place
    (:func:`check_out_path`: a ConfigError before any work) and picks it: ``out`` (a link
    followed), or a fresh ``runs/<command>/<scenario>/<UTC time>/`` (:func:`default_dir`).

    All or nothing (the default): inside ``with output as staging:`` every file goes into
    ``staging``, a hidden directory of a short name beside the final one (one file system, so
    the final rename is atomic).  On a clean exit it is renamed into place by one ``rename``,
    which the kernel refuses when the target has become a non-empty directory: two commands
    given the same ``--out`` never merge, the second says so in one line and leaves nothing.
    On any exception (Ctrl-C included) the staging directory is removed and the final one is
    untouched.  With ``force`` into a directory that holds files already, each staged file
    replaces its namesake there (atomically, one by one) and every other file stays: ``--force``
    overwrites what the command writes, never what it does not (``maglev report --out docs``).

    Per file (``per_file=True``), for a command whose files must survive a kill (a sweep's
    finished points, a served run): ``with output as path:`` claims the directory at once (the
    same refusing rename, of a staging directory holding only the marker below) and every file
    is written there atomically as it comes.

    Either way the directory being written holds a hidden marker, ``.maglev-writing``, with a
    token of this command's, removed at the end: a full file system (ENOSPC, a quota, a
    read-only mount) and a directory removed from under the command (its marker gone) are one
    ConfigError, and (all or nothing) leave nothing.
    """

    #: the marker of a directory being written: its token is this command's
    MARKER = ".maglev-writing"

    def __init__(self, path: Path, default: tuple[str, str | None] | None, force: bool, per_file: bool = False):
        """``default``: the (command, scenario) a default directory is named by, or None for ``out``."""
        self.path, self.default, self.force, self.per_file = Path(path), default, force, per_file
        self.token = f"{os.getpid()}-{os.urandom(8).hex()}"
        self.staging = self.path.parent / f".maglev-{self.token[-16:]}"
        self._merging = False  # --force into a directory that holds files (set on entry)

    @classmethod
    def claim(
        cls,
        command: str,
        out: Path | str | None = None,
        *,
        scenario: str | None = None,
        force: bool = False,
        per_file: bool = False,
    ) -> OutputDir:
        if out is None:
            naming = (command, scenario)
            return cls(default_dir(*naming), default=naming, force=False, per_file=per_file)
        return cls(check_out_path(as_path(out, "out_dir"), force), default=None, force=force, per_file=per_file)

    def _error(self, detail: str) -> ConfigError:
        """An error about the place: the ``out_dir`` field's (``--out``) for a place a user named."""
        if self.default is None:
            return FieldError("out_dir", detail, str(self.path))
        return ConfigError(f"{str(self.path)!r}: {detail}")

    @property
    def _written(self) -> Path:
        """The directory the files go into: the staging one, or (per file) the final one."""
        return self.path if self.per_file else self.staging

    def __enter__(self) -> Path:
        self.staging.parent.mkdir(parents=True, exist_ok=True)
        self.staging.mkdir()
        (self.staging / self.MARKER).write_text(self.token)
        self._merging = self.force and self.path.is_dir() and any(self.path.iterdir())
        if self.per_file:
            if self._merging:
                os.replace(self.staging / self.MARKER, self.path / self.MARKER)  # --force: write among its files
                self.staging.rmdir()
            else:
                self._rename_into_place()
        return self._written

    def _still_ours(self) -> bool:
        """Whether the directory written into is the one this command made (its marker's token)."""
        try:
            return (self._written / self.MARKER).read_text() == self.token
        except OSError:
            return False

    def __exit__(self, kind, error, tb) -> None:
        ours = self._still_ours()
        if ours:
            (self._written / self.MARKER).unlink()
        if kind is not None:
            if not self.per_file:
                shutil.rmtree(self.staging, ignore_errors=True)
            elif ours and not self._merging:
                with contextlib.suppress(OSError):  # claimed and left empty: as if never claimed
                    self.path.rmdir()
            self._raise_if_unwritable(error)
            return
        if not ours:
            if not self.per_file:
                shutil.rmtree(self.staging, ignore_errors=True)  # what another hand made in its place
                raise self._error("its staging directory was removed while the command ran: nothing was written")
            raise self._error("the directory was removed while the command wrote into it")
        if self.per_file:
            if self.default:
                mark_latest(self.path)
            return
        try:
            self._commit()
        except BaseException:
            shutil.rmtree(self.staging, ignore_errors=True)
            raise

    def _raise_if_unwritable(self, error: BaseException | None) -> None:
        """An exception from inside the ``with``: a file system that took no more files is one line."""
        if isinstance(error, OSError) and error.errno in _FULL:
            left = "nothing was written" if not self.per_file else "the files finished before it are kept"
            raise self._error(f"cannot write ({_FULL[error.errno]}): {left}") from error
        if isinstance(error, FileNotFoundError) and not (self.staging if not self.per_file else self.path).exists():
            raise self._error("the directory was removed while the command wrote into it") from error

    def _commit(self) -> None:
        if self.force and self.path.is_dir() and any(self.path.iterdir()):  # --force: merge, file by file
            for staged in sorted(p for p in self.staging.rglob("*") if not p.is_dir()):
                target = self.path / staged.relative_to(self.staging)
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(staged, target)
            shutil.rmtree(self.staging, ignore_errors=True)
        else:
            self._rename_into_place()
        if self.default:
            mark_latest(self.path)

    def _rename_into_place(self) -> None:
        """``rename(staging, path)``: atomic, and refused by the kernel when ``path`` is a
        directory that is not empty (another command's output); a default directory taken
        meanwhile (two commands in one second) gives way to the next free name."""
        while True:
            try:
                os.rename(self.staging, self.path)
                return
            except OSError as error:
                if error.errno not in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR):
                    if error.errno in _FULL:
                        raise self._error(f"cannot write ({_FULL[error.errno]})") from error
                    raise
                if self.default is None:
                    shutil.rmtree(self.staging, ignore_errors=True)
                    raise self._error(
                        "another command wrote there while this one ran; nothing of this one was written: "
                        "choose another"
                    ) from None
                self.path = default_dir(*self.default)
