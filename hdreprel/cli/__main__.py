"""``python -m hdreprel.cli``: the ``hdreprel`` command (a grid runs its children so)."""

import sys

from hdreprel.cli import main

sys.exit(main())
