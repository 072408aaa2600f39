"""A label map in the viewer (no browser): the page's "labels shown" list hides and shows labels
by a table upload (no new kernel), and offers only the blendings that draw label maps."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

import warpvol as wv

pytest.importorskip("trame")


def _scene():
    ct = wv.Volume(np.linspace(-1000, 1000, 12 * 12 * 12).reshape(12, 12, 12).astype(np.float32))
    seg = np.zeros((12, 12, 12), np.uint8)
    seg[2:10, 2:10, 2:6] = 1
    seg[2:10, 2:10, 6:10] = 2
    return ct, wv.LabelMap(seg, names={1: "left", 2: "right"})


def test_session_shows_and_hides_labels_without_a_new_kernel():
    from warpvol.march import built_configs
    from warpvol.viewer.session import Session

    ct, lm = _scene()
    s = Session(ct, wv.TransferFunction.preset("ct-bone"), device="cpu", size=(32, 32), labels=lm)
    assert s.blendings == ("composite",) and s.labels is not None
    with pytest.raises(ValueError, match="cannot draw the label map; use composite"):
        s.update(blending="maximum")
    both = s.render("full")
    configs = set(built_configs())
    s.show_labels([1])
    left = s.render("full")
    assert s.labels.hidden == {0, 2} and set(built_configs()) == configs
    assert np.abs(both.astype(int) - left.astype(int)).max() > 50
    s.show_labels([1, 2])
    np.testing.assert_array_equal(s.render("full"), both)


def test_page_lists_the_labels_and_its_toggle_reaches_the_frame():
    from warpvol.viewer.app import ViewerApp
    from warpvol.viewer.session import Session

    ct, lm = _scene()
    app = ViewerApp(Session(ct, "ct-bone", device="cpu", size=(32, 32), labels=lm))
    items = app.state.label_items
    assert [i["value"] for i in items] == [1, 2] and items[0]["title"] == "1 left"
    assert items[1]["props"]["color"] == wv.viewer.state.to_hex(lm.color(2)[:3])
    assert app.state.labels_visible == [1, 2] and app.state.blendings == ["composite"]

    async def toggle():  # the page's change arrives on the server's event loop, which schedules the frame
        app._on_labels(labels_visible=[2])
        await asyncio.sleep(0)

    asyncio.run(toggle())
    assert app.session.labels.hidden == {0, 1} and app.state.error == ""


def test_viewer_takes_a_label_map_alone_or_over_a_volume():
    ct, lm = _scene()
    v = wv.Viewer(lm, device="cpu", size=(32, 32))
    assert v.labels is not None and v.volume.data.dtype == np.uint16
    w = wv.Viewer(ct, "ct-bone", device="cpu", size=(32, 32), labels=lm)
    w.labels = w.labels.hide(2)
    assert w.session.labels.hidden == {2}
    plain = wv.Viewer(ct, "ct-bone", device="cpu", size=(32, 32))
    assert plain.labels is None and plain.app.state.label_items == []
    with pytest.raises(ValueError, match="one channel"):
        wv.Viewer(wv.Channels([ct, ct]), device="cpu")


def test_view_command_takes_the_label_options(tmp_path, monkeypatch):
    from warpvol import cli
    from warpvol.cli import view as view_cli

    seg = np.zeros((8, 8, 8), np.uint8)
    seg[2:6, 2:6, 2:6] = 3
    np.save(tmp_path / "seg.npy", seg)
    np.save(tmp_path / "ct.npy", np.zeros((8, 8, 8), np.int16))
    served = []
    monkeypatch.setattr(view_cli, "_serve", lambda viewer, args: served.append(viewer) or 0)
    base = ["--no-browser", "--device", "cpu"]
    assert cli.main(["view", str(tmp_path / "seg.npy"), "--as-labels", *base]) == 0
    assert served[-1].labels is not None and served[-1].labels.labels == (0, 3)
    assert cli.main(["view", str(tmp_path / "ct.npy"), "--labels", str(tmp_path / "seg.npy"), *base]) == 0
    assert served[-1].labels is not None and served[-1].volume.data.dtype == np.int16
    assert served[-1].app.state.label_items[0]["value"] == 3
