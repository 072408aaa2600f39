"""``python -m warpvol.cli``: the ``warpvol`` command (its entry point is :func:`warpvol.cli.main`)."""

import sys

from . import main

sys.exit(main())
