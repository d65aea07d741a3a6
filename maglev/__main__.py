"""``python -m maglev …`` is the ``maglev`` command."""

import sys

from maglev.cli import main

sys.exit(main())
