"""warpvol's benchmarks: run each as ``python -m bench.NAME`` from the repository root.

``WARPVOL_BENCH_IMPORT=FOLDER`` (a folder holding an older ``warpvol`` package, e.g. ``.baseline``
made by ``git archive <commit> warpvol``) makes any benchmark measure that warpvol instead of the
tree's: ``python -m`` puts the tree first on ``sys.path``, so it must be put before it here,
before a benchmark imports warpvol. The before/after rows of one GPU call come from this.
"""

import os as _os
import sys as _sys

if _os.environ.get("WARPVOL_BENCH_IMPORT"):
    _sys.path.insert(0, _os.environ["WARPVOL_BENCH_IMPORT"])
