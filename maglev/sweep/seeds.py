"""The sweep's seeds: every number a point draws derives from ``SeedSequence([sweep_seed, index, …])``.

So a point's run and a Monte-Carlo draw depend only on the sweep seed and the point's index,
never on the worker count, the executor or the order the points finish in.
"""

from __future__ import annotations

import numpy as np

#: the third word of a Monte-Carlo draw's seed sequence (a run's seed has two words)
DRAW_STREAM = 1


def run_seed(sweep_seed: int, index: int) -> int:
    """The seed of point ``index``'s run (its sensor noise and faults)."""
    return int(np.random.SeedSequence([sweep_seed, index]).generate_state(1)[0])


def draw_rng(sweep_seed: int, index: int) -> np.random.Generator:
    """The generator of Monte-Carlo draw ``index``: a stream apart from every run's seed."""
    return np.random.default_rng(np.random.SeedSequence([sweep_seed, index, DRAW_STREAM]))
