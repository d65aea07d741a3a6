"""Software in the loop: the twin in real time, its controller in another process, over UDP.

- :mod:`~maglev.sil.protocol`: the datagrams (observation 40 bytes, reply 16, START 40 or 64, the
  announcement; protocol 3 each followed by its CRC-32) and how a reply is judged;
- :mod:`~maglev.sil.options`: the settings of ``maglev serve`` and ``maglev client``;
- :mod:`~maglev.sil.link`: the twin's socket (the controller's address, arrival times, counts);
- :mod:`~maglev.sil.remote`: the remote controller as the run loop steps it (the held command);
- :mod:`~maglev.sil.pacing`: the wall-clock schedule and the per-tick callback that keeps it;
- :mod:`~maglev.sil.scheduling`: what both sides ask of the Linux scheduler (timer slack, time slice);
- :mod:`~maglev.sil.stop`: SIGINT and SIGTERM as a request to end the run cleanly;
- :mod:`~maglev.sil.stats`: the link's statistics in metrics.json;
- :mod:`~maglev.sil.server`, :mod:`~maglev.sil.client`: the two sides; :mod:`~maglev.sil.command`:
  ``maglev serve`` (bind first, then build).

The protocol, the timing model and an example client are in ``docs/sil.md``.
"""
