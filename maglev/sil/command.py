"""``maglev serve`` as a command: listen first, then build the run, serve it, print what happened.

    check the socket's options; bind it          (a client may announce itself from now on: its
                                                  datagrams wait in the socket, none is refused)
    import the physics; read and check the run's settings (``--config``, ``--set``);
    check the output's place                     (``OutputDir``, file by file: a served run's
                                                  files must survive a kill)
    build the run; serve it (``server.SilServer``: the directory made as serving starts); print
    the metrics and the link's statistics

Only the socket's modules are imported before it is bound (the run's settings are read by a
function called after the bind), so a client started with the twin (or before it) is never told
"connection refused" while the twin builds.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Mapping

from maglev.sil.link import TwinEndpoint
from maglev.sil.options import ServeOptions, is_loopback


def serve_command(
    scenario: str,
    overrides: Callable[[], Mapping],
    *,
    host: str,
    port: int | str,
    pace: str,
    deadline_ms: float | str | None,
    timeout_s: float | str,
    allow_remote: bool,
    out: str | None,
    force: bool,
    strict: bool,
) -> int:
    """``maglev serve``: serve, print the run's metrics and the link's statistics; the exit code.
    ``overrides()`` reads the run's settings, once the socket is bound; the options may be the
    command line's text (``ServeOptions`` parses and checks them)."""
    options = ServeOptions(
        host=host, port=port, pace=pace, deadline_ms=deadline_ms, timeout_s=timeout_s, allow_remote=allow_remote
    )
    endpoint = TwinEndpoint(options.host, options.port)
    listen_host, listen_port = endpoint.address
    if not is_loopback(options.host):
        print(
            f"maglev serve: warning: listening on {listen_host}:{listen_port}, not loopback: any host that can "
            "reach it can drive the twin (the datagrams are not authenticated)",
            file=sys.stderr,
        )
    print(f"maglev serve: bound udp://{listen_host}:{listen_port}; building the run", flush=True)
    with contextlib.ExitStack() as stack:
        stack.callback(endpoint.close)  # on every way out, before the physics is even imported
        from maglev.outputs import OutputDir
        from maglev.scenarios import registry
        from maglev.scenarios.scenario import ScenarioResult
        from maglev.sil.server import SilServer
        from maglev.sil.stats import format_statistics

        settings = overrides()  # a bad --config or --set: refused before an output is claimed
        output = OutputDir.claim("serve", out, scenario=registry.get(scenario).name, force=force, per_file=True)
        # the place checked now; the directory made when the run is served (SilServer.run), so a
        # signal while the run is built leaves nothing
        server = stack.enter_context(SilServer(scenario, settings, options, output, endpoint=endpoint))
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
