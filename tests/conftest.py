"""Shared test helpers: where the real scans live and how to skip when they are absent."""

import os
from pathlib import Path

import pytest

#: Real volumes for tests, beside the repository: ``<repo>/../shared/data`` (see its README.md).
#: ``WARPVOL_TEST_DATA`` points elsewhere; a folder that does not exist runs the suite as a bare clone
#: would (every test needing a scan takes its skip path): ``.ci/run`` does that once.
DATA = Path(os.environ.get("WARPVOL_TEST_DATA") or Path(__file__).resolve().parents[1].parent / "shared" / "data")


def requires_data(path: Path):
    """Mark a test (or fixture user) to be skipped when ``path`` under the shared data is missing."""
    return pytest.mark.skipif(not Path(path).exists(), reason=f"test data not found: {path}")


#: Modules whose module-scoped fixture is costly (a benchmark run, a Dask cluster, written stores, a
#: viewer server and its browser, whose tests follow one another on one page): under ``-n auto
#: --dist loadgroup`` (the README's and CI's command) each runs on one worker, in order, so its
#: fixture is built once, not once per worker that gets some of its tests.
ONE_WORKER = ("test_bench.py", "test_bench_error.py", "test_distributed.py", "test_streaming.py", "test_omezarr.py",
              "test_viewer_browser.py", "test_viewer_labels_browser.py", "test_viewer_access.py")


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.name in ONE_WORKER:
            item.add_marker(pytest.mark.xdist_group(item.path.stem))


import warp as wp  # noqa: E402

wp.config.log_level = wp.LOG_WARNING

from warpvol.log import init_warp  # noqa: E402

init_warp()  # as warpvol starts Warp: the CPU-only machine's CUDA-driver warning goes to the logger

#: Every test that takes the ``device`` fixture runs on the CPU, and on the first GPU when present.
DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])


@pytest.fixture(params=DEVICES)
def device(request):
    return request.param


def on_lut_grid(tf):
    """``tf`` with every control point moved to the nearest entry of its own lookup table.

    The kernels read a :data:`~warpvol.LUT_SIZE`-entry table over ``tf.domain``, linear between
    entries; the reference evaluates the control points exactly. With every point at an entry
    (``lo + i * (hi - lo) / (LUT_SIZE - 1)``) the piecewise-linear function is linear inside
    each table cell, so table and control points agree up to float32 rounding and a test can
    hold the kernels to 1e-4. The domain's ends are kept exactly, so the grid does not move.
    """
    import numpy as np  # noqa: PLC0415

    import warpvol as wv  # noqa: PLC0415

    lo, hi = tf.domain
    n = wv.LUT_SIZE - 1

    def snap(values):
        i = np.rint((np.asarray(values, dtype=np.float64) - lo) / (hi - lo) * n)
        out = np.where(i <= 0, lo, np.where(i >= n, hi, lo + i * ((hi - lo) / n)))
        if np.any(np.diff(out) <= 0):
            raise ValueError(f"control points {list(values)} collapse on the table's grid")
        return out

    color = list(zip(snap(tf.color_values), tf.colors))
    opacity = list(zip(snap(tf.opacity_values), tf.opacities))
    return wv.TransferFunction(color, opacity, opacity_unit_distance=tf.opacity_unit_distance, name=tf.name)
