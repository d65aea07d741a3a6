"""``maglev view``: its request (``ViewRequest``), and the command: simulate a scenario's first run
(or replay a run directory) and show it: served in meshcat, live or replayed, exported as a
standalone HTML page, or rendered to PNG.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

from pydantic import BeforeValidator, field_validator

from maglev.processes import signals_end_the_run
from maglev.request import FieldError, Flag, OutDir, Request, literal, path_or_none
from maglev.sil.options import resolve
from maglev.sim.errors import ConfigError
from maglev.view.animation import build_animation
from maglev.view.export import export_html
from maglev.view.live import play_live
from maglev.view.png import render_png
from maglev.view.scene import MaglevScene
from maglev.view.server import LOOPBACK, MeshcatServer, ViewerUnavailable

if TYPE_CHECKING:
    from maglev.sim.runner import RunResult


class ViewRequest(Request):
    """``maglev view``: the ``scenario``'s first run simulated with ``settings`` (or, a run
    directory, that run replayed) and shown in meshcat, listening on ``host`` (loopback by
    default; another address with a warning); ``live``: drawn as it is simulated, paced to real
    time; ``html``: a standalone replay written to that file; ``png``: frames rendered into
    that directory; ``wait``: serve until Ctrl-C (a command that writes files ends once they are
    written); a new run's results into ``out_dir`` (default a fresh ``runs/view/<scenario>/<time>/``).

    Here the shape of each is checked; where the files go (a writable place, a run directory
    of one run) is checked by :func:`view_command`, before anything runs."""

    scenario: Annotated[str, BeforeValidator(lambda v: os.fspath(v) if isinstance(v, os.PathLike) else v)]
    settings: dict[str, Any] = {}
    live: Flag = False
    html: Annotated[Path | None, path_or_none("html")] = None
    png: Annotated[Path | None, path_or_none("png")] = None
    wait: Flag = True
    out_dir: OutDir = None
    force: Flag = False
    progress: Flag = True
    host: str = LOOPBACK

    @field_validator("host")
    @classmethod
    def _host(cls, host: str) -> str:
        resolve(host, 0)  # an address this machine can resolve: a FieldError naming host otherwise
        return host


def loss_note(result) -> str:
    o = result.outcome
    return "" if o.status.ok else f" (the ball was lost: {o.status.value} at {o.t_end_s:.3f} s; shown up to the loss)"


def check_png_dir(path: Path, force: bool = False) -> Path:
    """``--png DIR``: a directory of frames, checked as ``--out`` is (``outputs.check_out_path``:
    not under a file, on a file system that takes files, new or empty unless ``force``: frames
    of an earlier render left beside this one's would read as one film), before anything runs."""
    from maglev.outputs import check_out_path

    try:
        return check_out_path(path, force=force)
    except FieldError as error:
        raise FieldError("png", error.detail, str(path)) from None


def check_replay(path: Path) -> None:
    """A directory given to replay holds one run (trace.csv and metrics.json); the directory of
    several runs (``maglev run --against``, a scenario's variants) is refused, naming them."""
    if not path.is_dir() or (path / "trace.csv").exists():
        return
    runs = sorted(str(sub) for sub in path.iterdir() if (sub / "trace.csv").exists())
    if runs:
        raise ConfigError(f"{str(path)!r} holds {len(runs)} runs, not one: view one of {', '.join(runs)}")
    raise ConfigError(f"{str(path)!r} is a directory but not a run (no trace.csv): give a run directory or a scenario")


def check_as_recorded(request: ViewRequest) -> None:
    """A run directory is replayed as it was recorded: nothing is simulated and no run written, so
    the options that would choose or keep a new run (``live``, ``out_dir``, run settings) are
    refused, not ignored (``force`` alone is harmless: there is nothing to overwrite)."""
    settings = {key: value for key, value in request.settings.items() if key != "force"}
    if request.live:
        raise FieldError("live", "simulates a scenario; a run directory is replayed as it was recorded")
    if request.out_dir is not None:
        raise FieldError(
            "out_dir", "a run directory is replayed, not run again: nothing goes there", str(request.out_dir)
        )
    if settings:  # named as settings: each option sets one (--duration is duration_s), --set any
        raise ConfigError(
            f"the run settings {', '.join(sorted(settings))} choose a scenario's new run; "
            "a run directory is replayed as it was recorded"
        )


def view_command(request: ViewRequest) -> int:
    """``maglev view``: simulate a scenario's first run (or replay a run directory) and show it.

    A live view (``live``) and a plain replay are served until Ctrl-C (``wait``); a command that
    asks for files (``html``, ``png``) ends once they are written.  ``png`` alone renders with
    MuJoCo and starts no server.  Where the files go is checked before anything runs.  Returns
    the exit code."""
    from maglev.outputs import OutputDir, check_file_path, load_run, write_scenario_run
    from maglev.scenarios import registry
    from maglev.sim.runner import prepare, run

    live, wait, progress, host = request.live, request.wait, request.progress, request.host
    html = None if request.html is None else str(check_file_path(request.html, "html", request.force))
    png = None if request.png is None else str(check_png_dir(request.png, request.force))
    replay = Path(request.scenario)
    check_replay(replay)
    if (replay / "metrics.json").exists():
        check_as_recorded(request)
        result, scenario, variant, prepared, output = load_run(replay), None, None, None, None
    else:
        scenario = registry.get(request.scenario)
        (variant, config), *rest = scenario.configs(request.settings)
        if rest:
            print(
                f"maglev view: showing the first of {len(rest) + 1} variants ({variant.label}); "
                "choose another with --set",
                file=sys.stderr,
            )
        prepared = prepare(config)  # designs the controller: a bad setting stops here, before any output
        output = OutputDir.claim("view", request.out_dir, scenario=scenario.name, force=request.force)
        result = None
    if host != LOOPBACK:
        print(
            f"maglev view: warning: the viewer listens on {host}: anyone who can reach this machine there can open it",
            file=sys.stderr,
        )
    serve = (live or not (html or png)) and wait

    def keep(result: RunResult) -> None:
        # only a new run is kept (a replay has its result from the start): these are set
        assert scenario is not None and variant is not None and output is not None
        with output as staging:
            write_scenario_run(scenario, variant, result, scenario.metrics(result), staging, single=True, figure=False)
        print(f"{scenario.title}: {result.outcome.status.value}{loss_note(result)}; results in {output.path}/")

    with signals_end_the_run():
        if live or html or not png:
            try:
                result = _show(prepared, result, live, html, serve, progress, host, keep)
            except ViewerUnavailable as error:
                if result is None:  # the simulation still runs and its results are kept
                    assert prepared is not None  # (a new run)
                    keep(result := run(prepared, progress=progress))
                print(f"maglev view: error: {error}", file=sys.stderr)
                return 3
        elif result is None:
            assert prepared is not None  # (a new run)
            keep(result := run(prepared, progress=progress))
        if png:
            count = render_png(result, Path(png))
            print(f"{count} frames rendered by MuJoCo into {png}/")
    return 0


def _show(prepared, result, live: bool, html: str | None, serve: bool, progress: bool, host: str, keep):
    """Run (live, or then replay) in a meshcat scene; export ``html``; serve while ``serve``."""
    from maglev.outputs import write_text_atomic
    from maglev.sim.runner import run
    from maglev.twin.model import load_model

    with MeshcatServer(host) as server:
        if serve or live:  # an export alone builds its page on the server and ends: nothing to open
            print(f"meshcat: open {server.url}", flush=True)
        config = result.config if result is not None else prepared.config
        scene = MaglevScene(server.vis, load_model(**config.plant_overrides()))
        if result is None:
            result = play_live(scene, prepared, progress=progress) if live else run(prepared, progress=progress)
            keep(result)
        if html or not live:  # the live scene holds its last frame; a replay and the export need the animation
            server.vis.set_animation(build_animation(scene, result), play=True)
        if html:
            try:
                write_text_atomic(Path(html), export_html(server.vis, result))
            except OSError as error:  # the place a user named cannot take a file
                raise FieldError("html", f"cannot write it ({literal(str(error.strerror))})", html) from error
            print(f"standalone replay written to {html}")
        if serve:
            print("serving; press Ctrl-C to stop", flush=True)
            try:
                while True:
                    time.sleep(0.5)
            except KeyboardInterrupt:
                print("stopped", file=sys.stderr)
    return result
