"""``maglev serve``: a scenario's twin at its control rate, driven by a controller in another process.

    prepare the run as ``maglev run`` does (plant, reference, disturbances, faults)
    listen; the first datagram announces the controller     none within timeout_s: no_controller
    START; ``sim.runner.run`` with a RemoteController in the controller's place and a Pacer
        as its per-tick callback; END
    write trace.csv, metrics.json (the link's statistics under "sil") and figure.png

The run is the one loop every run uses (``sim.loop.simulate``): the remote controller is
stepped like any other, so with ``--pace none`` and the same settings and seed a remote copy of
an in-process law reproduces the in-process run bit for bit.  SIGINT and SIGTERM end the run
at the next tick with its outputs complete; the exit code is then 128 + the signal's number.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from maglev.outputs import fresh_out_dir, mark_latest, write_scenario_run
from maglev.scenarios import registry
from maglev.scenarios.scenario import Scenario, ScenarioResult, Variant
from maglev.sil.link import TwinEndpoint
from maglev.sil.options import ServeOptions, is_loopback
from maglev.sil.pacing import Pacer, TickClock
from maglev.sil.remote import RemoteController
from maglev.sil.scheduling import short_time_slice, timer_slack
from maglev.sil.stats import format_statistics, machine_busy_s, sil_statistics
from maglev.sil.stop import StopRequest
from maglev.sim.loop import TRACE_COLUMNS, Outcome, Trace
from maglev.sim.runner import RunResult, prepare, run
from maglev.sim.status import RunStatus

LABEL = "remote controller"


@dataclass(frozen=True)
class Served:
    """A finished serving session: the run, its metrics and link statistics, where they went."""

    scenario: Scenario
    variant: Variant
    result: RunResult
    metrics: dict
    statistics: dict
    out_dir: Path
    stopped_by: str | None
    exit_code: int  # 128 + the signal's number if one ended the run, else 0


class SilServer:
    """One serving session: the run prepared and the socket bound on construction (so a bad
    setting fails before anything listens), served by :meth:`run`.

    Only the first of a scenario's variants is served (``other_variants`` counts the rest).
    """

    def __init__(
        self,
        scenario_name: str,
        overrides: Mapping,
        options: ServeOptions,
        out: Path | str | None = None,
        force: bool = False,
    ):
        self.scenario = registry.get(scenario_name)
        (self.variant, config), *rest = self.scenario.configs(overrides)
        self.other_variants = len(rest)
        self.options = options
        self.budget_s = options.reply_budget_s(config.dt)
        self.prepared = prepare(config)
        self.out_dir = fresh_out_dir(f"serve-{self.scenario.name}", out, force)
        self.endpoint = TwinEndpoint(options.host, options.port)

    @property
    def address(self) -> tuple[str, int]:
        return self.endpoint.address

    def close(self) -> None:
        self.endpoint.close()

    def __enter__(self) -> SilServer:
        return self

    def __exit__(self, *exc: object) -> Literal[False]:
        self.close()
        return False

    def run(self, log: Callable[[str], None] | None = None) -> Served:
        """Wait for a controller, run the scenario with it, write the outputs.  A signal ends the
        run, never the writing: SIGINT and SIGTERM are caught until the outputs are complete."""
        with StopRequest() as stop:
            result, remote, clock, cpu = self._run(stop, log)
            stopped_by, exit_code = stop.signal, stop.exit_code
            period_s = self.prepared.plant.control_period_s
            statistics = sil_statistics(self.options, self.endpoint, remote, clock, period_s)
            statistics |= {"twin_cpu_s": None, "machine_busy_cores": None} | cpu | {"stopped_by": stopped_by}
            metrics = self.scenario.metrics(result) if len(result.trace) else {}
            self._write(result, metrics, statistics)
        return Served(self.scenario, self.variant, result, metrics, statistics, self.out_dir, stopped_by, exit_code)

    def _run(self, stop: StopRequest, log) -> tuple[RunResult, RemoteController | None, TickClock | None, dict]:
        """(the run, its remote controller, its clock, the processor time it took: the twin's
        [s] and the whole machine's [cores])."""
        options, prepared, endpoint = self.options, self.prepared, self.endpoint
        plant = prepared.plant
        waited_from = time.perf_counter()
        peer = endpoint.await_controller(options.timeout_s, stop)
        if peer is None:
            why = (
                f"stopped by {stop.signal} before a controller announced itself"
                if stop.requested
                else f"no controller announced itself within {options.timeout_s:g} s"
            )
            return _unrun(prepared, why, time.perf_counter() - waited_from), None, None, {}
        if log is not None:
            log(
                f"controller at {peer[0]}:{peer[1]}; running {prepared.config.duration_s:g} s at "
                f"{prepared.config.rate_hz:g} Hz, pace {options.pace}"
            )
        clock = TickClock(plant.control_period_s) if options.realtime else None
        remote = RemoteController(
            endpoint, plant, float(prepared.reference_m[0]), self.budget_s, options.timeout_s, clock, stop
        )
        remote.reset(plant.gap_m)
        cpu_from, busy_from = time.process_time(), machine_busy_s()
        with timer_slack(), short_time_slice():
            result = run(
                dataclasses.replace(prepared, controller=remote),
                progress=False,
                on_tick=Pacer(remote, clock, stop),
                tick_every=1,
            )
        cpu = {"twin_cpu_s": time.process_time() - cpu_from, "machine_busy_cores": None}
        if busy_from is not None and result.wall_time_s > 0:
            busy_to = machine_busy_s()
            if busy_to is not None:  # /proc/stat could not be read this time
                cpu["machine_busy_cores"] = (busy_to - busy_from) / result.wall_time_s
        endpoint.send_end()
        result = dataclasses.replace(_ended(result, remote, stop, options.timeout_s), controller_label=LABEL)
        return result, remote, clock, cpu

    def _write(self, result: RunResult, metrics: dict, statistics: dict) -> None:
        """trace.csv, metrics.json (with "sil") and, if anything ran, figure.png; then ``latest``."""
        extra = {"controller": "remote", "sil": statistics}
        write_scenario_run(
            self.scenario,
            self.variant,
            result,
            metrics,
            self.out_dir,
            single=True,
            extra=extra,
            figure=len(result.trace) > 0,
        )
        mark_latest(self.out_dir)


def _unrun(prepared, message: str, waited_s: float) -> RunResult:
    """The result of a run that never started: no samples, status no_controller, the wall
    time spent waiting (a real-time factor of 0)."""
    plant = prepared.plant
    trace = Trace({name: np.empty(0) for name in TRACE_COLUMNS})
    return RunResult(
        prepared.config,
        trace,
        Outcome(RunStatus.NO_CONTROLLER, plant.time_s, message),
        waited_s,
        plant.voltage_limit_V,
        prepared.target_m,
        LABEL,
    )


def _ended(result: RunResult, remote: RemoteController, stop: StopRequest, timeout_s: float) -> RunResult:
    """The outcome of a run the server ended: a lost controller, or a stop request."""
    outcome = result.outcome
    if not outcome.status.ok:
        return result
    if remote.lost:
        why = f"no valid reply for {timeout_s:g} s: the controller was lost at t = {remote.lost_at_s:.3f} s"
        outcome = Outcome(RunStatus.NO_CONTROLLER, outcome.t_end_s, why, outcome.last_good_state)
    elif stop.requested:
        outcome = dataclasses.replace(outcome, message=f"stopped by {stop.signal} at t = {outcome.t_end_s:.3f} s")
    return dataclasses.replace(result, outcome=outcome)


def serve_command(
    scenario: str,
    overrides: Mapping,
    *,
    host: str,
    port: int,
    pace: str,
    deadline_ms: float | None,
    timeout_s: float,
    allow_remote: bool,
    out: str | None,
    force: bool,
    strict: bool,
) -> int:
    """``maglev serve``: serve, print the run's metrics and the link's statistics; the exit code."""
    options = ServeOptions(
        host=host, port=port, pace=pace, deadline_ms=deadline_ms, timeout_s=timeout_s, allow_remote=allow_remote
    )
    with SilServer(scenario, overrides, options, out, force) as server:
        listen_host, listen_port = server.address
        if not is_loopback(options.host):
            print(
                f"maglev serve: warning: listening on {listen_host}:{listen_port}, not loopback: any host that can "
                "reach it can drive the twin (the datagrams are not authenticated)",
                file=sys.stderr,
            )
        if server.other_variants:
            print(
                f"maglev serve: serving the first of {server.other_variants + 1} variants ({server.variant.label}); "
                "choose another with --set",
                file=sys.stderr,
            )
        print(
            f"maglev serve: {server.scenario.title}: listening on udp://{listen_host}:{listen_port}, pace "
            f"{options.pace}; waiting {options.timeout_s:g} s for a controller "
            f"(maglev client --port {listen_port} --controller NAME)",
            flush=True,
        )
        served = server.run(log=lambda line: print(f"maglev serve: {line}", flush=True))
    result = served.result
    print(ScenarioResult(served.scenario, [(served.variant, result, served.metrics)], {}).table())
    if result.outcome.message:
        print(result.outcome.message)
    print(format_statistics(served.statistics))
    files = "trace.csv, metrics.json, figure.png" if len(result.trace) else "trace.csv, metrics.json"
    print(f"written to {served.out_dir}/ ({files})")
    if served.exit_code:
        return served.exit_code
    return 1 if strict and not result.outcome.status.ok else 0
