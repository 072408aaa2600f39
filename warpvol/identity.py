"""Which warpvol this is: the version number and the package's file, for the Dask probe that
checks every worker runs the same one (:mod:`warpvol.distributed.cluster`).

The one version number is the ``__version__`` literal in ``warpvol/__init__.py`` (pyproject.toml
reads it the same way, without importing; tests/test_version.py). It is read here from that file,
not imported, because the package door imports the movie code that reaches the probe: an import
of the door from below would close a circle (tests/test_architecture.py).
"""

from __future__ import annotations

import ast
import functools
import os

__all__ = ["PACKAGE_FILE", "version"]

#: ``warpvol/__init__.py`` of this copy of warpvol: what ``warpvol.__file__`` is once imported.
PACKAGE_FILE = os.path.join(os.path.dirname(__file__), "__init__.py")


@functools.cache
def version() -> str:
    """``warpvol.__version__``, read from :data:`PACKAGE_FILE`."""
    with open(PACKAGE_FILE, encoding="utf-8") as fh:
        tree = ast.parse(fh.read(), PACKAGE_FILE)
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__version__" for t in node.targets):
            return ast.literal_eval(node.value)
    raise RuntimeError(f"{PACKAGE_FILE} assigns no __version__ literal; reinstall warpvol")
