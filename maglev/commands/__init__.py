"""The ``maglev`` commands, one module each.

Every module declares ``HELP`` (one line for ``maglev --help``), ``add_arguments(parser)``
(its options, all taken as text) and ``main(args) -> int`` (check the text with the run
configuration's checkers, call the library, print).  ``maglev.cli`` builds the parser from
:data:`COMMANDS` and dispatches; a module's heavy imports happen inside ``main``, so
``maglev --help`` and ``maglev list`` start fast.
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
