"""The viewer on a streamed volume (issue #30 item 2): while the view moves, a frame draws what is
resident, asks for at most ``frames.INTERACTIVE_BRICKS`` bricks and waits for none; at rest the
still frames ask for the rest and the view converges to the in-core picture."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("zarr")
pytest.importorskip("tensorstore")
pytest.importorskip("ome_zarr_models")

import warpvol as wv  # noqa: E402
from warpvol.streaming.dispatch import StreamedVolume  # noqa: E402
from warpvol.viewer import frames  # noqa: E402
from warpvol.viewer.session import Session  # noqa: E402


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    z, y, x = np.mgrid[:64, :64, :64]
    r2 = (x - 31.5) ** 2 + (y - 31.5) ** 2 + (z - 31.5) ** 2
    vol = wv.Volume((1000.0 * np.exp(-r2 / 500.0)).astype(np.uint16), spacing=(1.0, 1.0, 1.0))
    return vol, wv.save_ome_zarr(vol, tmp_path_factory.mktemp("vs") / "ball.ome.zarr", chunks=8, progress=False)


def test_a_moving_view_asks_for_few_bricks_then_converges_at_rest(store):
    vol, path = store
    s = Session(StreamedVolume(wv.open_multiscale(path), memory_budget="16 MiB"), device="cpu", size=(96, 80))
    r = s.renderer
    assert r.progressive
    finer = int(r.table.offsets[len(r.table.levels) - 1])  # entries below: all but the coarsest level's

    def asked():  # bricks asked for beyond the coarsest level (read and pinned when the stream opens)
        return sum(1 for e in r.request_log if e < finer)

    s.render("interactive")
    assert 0 < asked() <= frames.INTERACTIVE_BRICKS, asked()
    assert r.refining  # more is wanted: the still frames will ask for it
    for _ in range(50):  # at rest: still frames until the bricks stop arriving
        rgb = s.render("still")
        if not r.refining:
            break
    assert not r.refining
    assert asked() > 2 * frames.INTERACTIVE_BRICKS  # the rest came at rest (a first frame wants ~4x the cap)
    want = frames.render_frame(wv.Renderer(vol, s.renderer.tf, device="cpu", interpolation="exact"), s.camera,
                               s.frame_settings("still"))
    assert rgb.shape == want.shape and np.abs(rgb.astype(int) - want).max() <= 1
