"""Shared test helpers: where the real scans live and how to skip when they are absent."""

from pathlib import Path

import pytest

#: Real volumes for tests, beside the repository: ``<repo>/../shared/data`` (see its README.md).
DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def requires_data(path: Path):
    """Mark a test (or fixture user) to be skipped when ``path`` under the shared data is missing."""
    return pytest.mark.skipif(not Path(path).exists(), reason=f"test data not found: {path}")


import warp as wp  # noqa: E402

wp.config.log_level = wp.LOG_WARNING

#: Every test that takes the ``device`` fixture runs on the CPU, and on the first GPU when present.
DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])


@pytest.fixture(params=DEVICES)
def device(request):
    return request.param
