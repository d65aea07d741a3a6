"""The ``maglev`` commands, one module each.

Every module declares ``HELP`` (one line for ``maglev --help``), ``add_arguments(parser)``
(its options, all taken as text) and ``main(args) -> int``.  ``maglev.cli`` builds the parser
from :data:`COMMANDS` and dispatches; a module's heavy imports happen inside ``main``, so
``maglev --help`` and ``maglev list`` start fast.

The style (``sweep.py`` is the model; ``maglev.request`` says why):

- ``main`` parses the options' text into the command's typed request (a pydantic
  ``maglev.request.Request``: ``SweepRequest.of(grid=parse_grid(args.grid), ...)``) and calls
  the library function the Python API calls with the same request (``maglev.sweep.execute``);
  then it prints.  Nothing is checked here that the request does not check.
- An error about a field is a ``maglev.request.FieldError``: the library names the field
  (``grid``), ``maglev.cli`` names it by its option (``--grid``; ``OPTIONS`` in the module maps
  a field whose option is not ``--field-name``), the API by its keyword (``grid=``).
- Outputs go through ``maglev.outputs.OutputDir`` (all or nothing, or ``per_file=True``), into
  ``runs/<command>/<scenario>/<time>/`` by default.

A new option is a field on the request (its type, one validator if needed), its text parsed
here, its keyword in ``maglev.api``.  Every command that takes more than a name has its
request: ``run``, ``analyze``, ``design``, ``linearize`` and ``report`` in ``maglev.request``;
``sweep``'s in ``maglev.sweep.plan``, ``calibrate``'s in ``maglev.calibrate.command``, ``view``'s
in ``maglev.view.command``, ``serve``'s and ``client``'s in ``maglev.sil.options``; ``config``
prints the run configuration its options make, so its request is ``RunConfig`` itself
(``maglev.sim.config``); ``list`` takes nothing.
"""

from __future__ import annotations

#: the command names, in ``maglev --help``'s order, and the module that implements each
COMMANDS = {
    "report": "report",
    "run": "run",
    "view": "view",
    "sweep": "sweep",
    "analyze": "analyze",
    "calibrate": "calibrate",
    "serve": "serve",
    "client": "client",
    "list": "listing",
    "config": "config",
    "design": "design",
    "linearize": "linearize",
}
