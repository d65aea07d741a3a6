"""The meshcat server, bound to one address (``python -m maglev.view.meshcat_server --host H``).

meshcat-python's own server binds its ZeroMQ socket to 127.0.0.1 but its web server to every
interface.  This one binds both to ``--host`` (127.0.0.1 unless the user asks otherwise), and
prints ``zmq_url=…`` and ``web_url=…`` as meshcat's does, so ``meshcat.Visualizer(zmq_url=…)``
drives it.  It exits when its parent does (``maglev.processes.die_with_parent`` is its
``preexec_fn``; it also checks, every second, that its parent is still the one it had).
"""

from __future__ import annotations

import argparse
import os

from meshcat.servers.zmqserver import ZMQWebSocketBridge


class BoundBridge(ZMQWebSocketBridge):
    """meshcat's bridge with its web server listening on ``host`` only."""

    def make_app(self):
        app = super().make_app()
        listen, host = app.listen, self.host
        app.listen = lambda port, **kwargs: listen(port, address=host, **kwargs)
        return app


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--host", default="127.0.0.1", help="the address both sockets bind (default loopback)")
    args = parser.parse_args(argv)
    parent = os.getppid()
    bridge = BoundBridge(host=args.host)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)

    def orphaned() -> None:
        if os.getppid() != parent:
            bridge.ioloop.stop()

    import tornado.ioloop

    tornado.ioloop.PeriodicCallback(orphaned, 1000).start()
    bridge.run()


if __name__ == "__main__":
    main()
