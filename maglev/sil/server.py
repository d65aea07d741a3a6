"""``maglev serve``: a scenario's twin at its control rate, driven by a controller in another process.

    listen (first: a client's early announcements queue in the socket while the run is built)
    prepare the run as ``maglev run`` does (plant, reference, disturbances, faults)
    the first datagram announces the controller             none within timeout_s: no_controller
    START; ``sim.runner.run`` with a RemoteController in the controller's place and a Pacer
        as its per-tick callback; END
    write trace.csv, metrics.json (the link's statistics under "sil") and figure.png

The run is the one loop every run uses (``sim.loop.simulate``): the remote controller is
stepped like any other, so with ``--pace none`` and the same settings and seed a remote copy of
an in-process law reproduces the in-process run bit for bit.  The loop's limit on one
controller step (``controller_time_limit_s``) is set beyond ``--timeout``: a remote controller's
wait is bounded by the link's own rules (``remote``), not by the in-process one.

A status means what it means in-process: a non-finite reply is ``controller_error``; a
controller lost to silence is ``no_controller``; SIGINT and SIGTERM end the run at the next
tick as ``stopped``, with its outputs complete, and the exit code is then 128 + the signal's
number.  metrics.json names the controller ``remote`` (the twin does not know its law) and
records what the client announced (``remote_controller``).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from maglev.outputs import OutputDir, write_scenario_run
from maglev.scenarios import registry
from maglev.scenarios.scenario import Scenario, Variant
from maglev.sil.link import TwinEndpoint
from maglev.sil.options import ServeOptions
from maglev.sil.pacing import Pacer, TickClock
from maglev.sil.remote import RemoteController
from maglev.sil.scheduling import short_time_slice, timer_slack
from maglev.sil.stats import machine_cores, machine_times_s, sil_statistics
from maglev.sil.stop import StopRequest
from maglev.sim.loop import TRACE_COLUMNS, Outcome, Trace
from maglev.sim.runner import RunResult, prepare, run
from maglev.sim.status import RunStatus

#: settings of the in-process controller, which the twin serving a remote one does not know
TWIN_UNKNOWN = ("controller", "controller_params")
LABEL = "remote controller"
#: the loop's limit on one controller step, beyond the longest wait a remote tick can make [s]
LIMIT_BEYOND_TIMEOUT_S = 1.0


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
    """One serving session: the socket bound, then the run prepared, on construction (a bad
    setting closes the socket again), served by :meth:`run`.  ``endpoint``: a socket already
    bound (``maglev serve`` binds before it imports what the run needs), else one is bound here.

    Only the first of a scenario's variants is served (``other_variants`` counts the rest).
    """

    def __init__(
        self,
        scenario_name: str,
        overrides: Mapping,
        options: ServeOptions,
        out: OutputDir | Path | str | None = None,
        force: bool = False,
        receive_buffer_bytes: int | None = None,
        endpoint: TwinEndpoint | None = None,
    ):
        self.options = options
        self.endpoint = endpoint or TwinEndpoint(options.host, options.port, receive_buffer_bytes)
        try:
            self.scenario = registry.get(scenario_name)
            (self.variant, config), *rest = self.scenario.configs(overrides)
            self.other_variants = len(rest)
            self.budget_s = options.reply_budget_s(config.dt)
            limit_s = options.timeout_s + LIMIT_BEYOND_TIMEOUT_S
            self.prepared = prepare(config.with_overrides({"controller_time_limit_s": limit_s}))
            # the one output policy (``maglev.outputs.OutputDir``), file by file (a served run's files
            # must survive a kill): the place checked now, the directory made when serving starts
            if isinstance(out, OutputDir):
                if not out.per_file:
                    raise ValueError("SilServer: the OutputDir must be a per-file one (per_file=True)")
                self.output = out
            else:
                self.output = OutputDir.claim("serve", out, scenario=self.scenario.name, force=force, per_file=True)
            self.out_dir = self.output.path
        except BaseException:
            self.endpoint.close()
            raise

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
        with StopRequest() as stop, self.output:
            result, remote, clock, cpu = self._run(stop, log)
            stopped_by, exit_code = stop.signal, stop.exit_code
            period_s = self.prepared.plant.control_period_s
            statistics = sil_statistics(self.options, self.endpoint, remote, clock, period_s)
            unmeasured = {"twin_cpu_s": None, "machine_busy_cores": None, "machine_steal_cores": None}
            statistics |= unmeasured | cpu | {"stopped_by": stopped_by}
            metrics = self.scenario.metrics(result) if len(result.trace) else {}
            self._write(result, metrics, statistics)
        return Served(self.scenario, self.variant, result, metrics, statistics, self.out_dir, stopped_by, exit_code)

    def _run(self, stop: StopRequest, log) -> tuple[RunResult, RemoteController | None, TickClock | None, dict]:
        """(the run, its remote controller, its clock, the processor time it took: the twin's
        [s] and the whole machine's [cores])."""
        options, prepared, endpoint = self.options, self.prepared, self.endpoint
        plant = prepared.plant
        waited_from = time.monotonic()
        if log is not None:
            endpoint.on_foreign = lambda sender: log(
                f"refused a second client at {sender[0]}:{sender[1]} (serving {endpoint.peer_text})"
            )
        peer = endpoint.await_controller(options.timeout_s, stop)
        if peer is None:
            status = RunStatus.STOPPED if stop.requested else RunStatus.NO_CONTROLLER
            why = (
                f"stopped by {stop.signal} before a controller announced itself"
                if stop.requested
                else f"no controller announced itself within {options.timeout_s:g} s"
            )
            return _unrun(prepared, status, why, time.monotonic() - waited_from), None, None, {}
        if log is not None:
            described = f" ({endpoint.peer_description})" if endpoint.peer_description else ""
            log(
                f"controller at {endpoint.peer_text}{described}, protocol {endpoint.peer_version}; running "
                f"{prepared.config.duration_s:g} s at {prepared.config.rate_hz:g} Hz, pace {options.pace}"
            )
        clock = TickClock(plant.control_period_s) if options.realtime else None
        remote = RemoteController(
            endpoint, plant, float(prepared.reference_m[0]), self.budget_s, options.timeout_s, clock, stop
        )
        remote.reset(plant.gap_m)
        cpu_from, machine_from = time.process_time(), machine_times_s()
        with timer_slack(), short_time_slice():
            result = run(
                dataclasses.replace(prepared, controller=remote),
                progress=False,
                on_tick=Pacer(remote, clock, stop),
                tick_every=1,
            )
        cpu = {"twin_cpu_s": time.process_time() - cpu_from} | machine_cores(machine_from, result.wall_time_s)
        endpoint.send_end()
        result = dataclasses.replace(_ended(result, remote, stop, options.timeout_s), controller_label=LABEL)
        return result, remote, clock, cpu

    def _write(self, result: RunResult, metrics: dict, statistics: dict) -> None:
        """trace.csv, metrics.json (with "sil") and, if anything ran, figure.png (the output's
        ``latest`` link is its ``OutputDir``'s: a default directory only)."""
        config = {key: value for key, value in result.config.as_dict().items() if key not in TWIN_UNKNOWN}
        announced = {"protocol": self.endpoint.peer_version, "announced": self.endpoint.peer_description}
        extra = {"config": config, "controller": "remote", "remote_controller": announced, "sil": statistics}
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


def _unrun(prepared, status: RunStatus, message: str, waited_s: float) -> RunResult:
    """The result of a run that never started: no samples, ``status`` (no_controller, or
    stopped), the wall time spent waiting (a real-time factor of 0)."""
    plant = prepared.plant
    trace = Trace({name: np.empty(0) for name in TRACE_COLUMNS})
    return RunResult(
        prepared.config,
        trace,
        Outcome(status, plant.time_s, message),
        waited_s,
        plant.voltage_limit_V,
        prepared.target_m,
        LABEL,
    )


def _ended(result: RunResult, remote: RemoteController, stop: StopRequest, timeout_s: float) -> RunResult:
    """The outcome of a run the link ended: a lost controller (no_controller), a stop request
    (stopped), a non-finite reply (the loop's controller_error, said as a reply); a ball lost
    first stays as the loop judged it."""
    outcome = result.outcome
    t_s, state = outcome.t_end_s, outcome.last_good_state
    if remote.ended == "non_finite" and outcome.status is RunStatus.CONTROLLER_ERROR:
        why = f"the remote controller replied {remote.non_finite_command} to tick {remote.seq - 1} at t = {t_s:.3f} s"
        error = {"type": "ControllerError", "message": why, "traceback": ""}
        outcome = Outcome(RunStatus.CONTROLLER_ERROR, t_s, why, state, error)
    elif remote.ended == "lost" and outcome.status is RunStatus.CONTROLLER_ERROR:
        why = f"no reply for {timeout_s:g} s: the controller was lost at t = {remote.lost_at_s:.3f} s"
        outcome = Outcome(RunStatus.NO_CONTROLLER, t_s, why, state)
    elif stop.requested and (remote.ended == "stopped" or outcome.status is RunStatus.OK):
        outcome = Outcome(RunStatus.STOPPED, t_s, f"stopped by {stop.signal} at t = {t_s:.3f} s", state)
    return dataclasses.replace(result, outcome=outcome)
