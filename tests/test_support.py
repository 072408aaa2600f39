"""The support tables (warpvol/support.py, issue #31 item 4): generated from the tables' keys, every
feature a kernel path declares refused is refused with the one message naming the feature and the
path, and every one it takes (itself or another way) renders."""

from __future__ import annotations

import re

import numpy as np
import pytest

import warpvol as wv
from warpvol.march.config import RenderConfig
from warpvol.resources import IN_CORE
from warpvol.support import FEATURES, SUPPORTED, Instead, PathSupport, Refused

W, H = 12, 10
EXACT = dict(interpolation="exact")


def paths():
    from warpvol.distributed.renderer import SORT_LAST
    from warpvol.streaming.kernel import STREAMED

    return {"in-core": IN_CORE, "streamed": STREAMED, "sort-last": SORT_LAST}


#: A kernel configuration using each feature and nothing else (of the exact, composite base).
CONFIGS = {
    "blending": dict(blending="maximum"),
    "texture": dict(interpolation="texture"),
    "stats": dict(stats=True),
    "depth": None,  # see config_with
    "batched": dict(batched=True),
    "clip_planes": dict(clip_planes=2),
    "crop_box": dict(crop_box=True),
    "meshes": dict(meshes=True),
    "labels": dict(labels="nearest"),
    "channels": dict(channels=2, combine="additive"),
    "slab": dict(slab=True),
}


def config_with(feature: str):
    if feature == "depth":  # a composite config switches depth off (only isosurface keeps it): ask the settings
        return wv.RenderSettings(depth=True, **EXACT)
    return RenderConfig(**{**EXACT, **CONFIGS[feature]})


def test_every_feature_has_a_config_and_every_path_declares_every_feature():
    assert set(CONFIGS) == set(FEATURES)
    for name, path in paths().items():
        assert set(path.table) == set(FEATURES), name
    for feature in FEATURES:  # each config uses its feature and no other
        used = [f for f in FEATURES if FEATURES[f].used(config_with(feature))]
        assert used == [feature]
    assert not [f for f in FEATURES if FEATURES[f].used(RenderConfig(**EXACT))]


def test_a_table_missing_a_feature_or_naming_an_unknown_one_is_refused():
    table = dict.fromkeys(FEATURES, SUPPORTED)
    del table["meshes"]
    with pytest.raises(ValueError, match=r"missing \['meshes'\]"):
        PathSupport("p", "p volumes", table)
    with pytest.raises(ValueError, match=r"unknown \['fog'\]"):
        PathSupport("p", "p volumes", {**dict.fromkeys(FEATURES, SUPPORTED), "fog": SUPPORTED})


@pytest.mark.parametrize("path_name", ["in-core", "streamed", "sort-last"])
@pytest.mark.parametrize("feature", list(FEATURES))
def test_each_path_asks_its_table(path_name, feature):
    path = paths()[path_name]
    cfg = config_with(feature)
    entry = path.table[feature]
    if isinstance(entry, Refused):
        with pytest.raises(ValueError) as err:
            path.check(cfg)
        msg = str(err.value)
        assert msg == path.message(cfg, [feature])
        assert msg.startswith(f"{path.label} do not take {FEATURES[feature].text(cfg)} yet")
        assert entry.remedy in msg
    else:
        path.check(cfg)  # taken: no refusal


def test_features_refused_for_one_reason_are_named_in_one_message():
    from warpvol.distributed.renderer import SORT_LAST

    s = wv.RenderSettings(stats=True, depth=True, **EXACT)  # one entry (_NO_COUNTS) for both
    with pytest.raises(ValueError, match=r"sort-last slabs do not take stats, depth yet \(a DistributedRenderer"):
        SORT_LAST.check(s)


def test_sort_last_asks_the_settings_where_the_config_drops_a_feature():
    # composite switches depth off in its config; sort-last still refuses depth=True (asked of the settings)
    from warpvol.distributed.renderer import SORT_LAST

    s = wv.RenderSettings(depth=True, **EXACT)
    assert not s.config().depth
    with pytest.raises(ValueError, match=r"sort-last slabs do not take depth yet \(a DistributedRenderer records no "
                                         r"stats or depth\)"):
        SORT_LAST.check(s)


# -- end to end: the renderers ask their path's table -------------------------------------------------

def _volume():
    z, y, x = np.indices((16, 16, 16))
    data = (1000 * np.exp(-((z - 7.5) ** 2 + (y - 7.5) ** 2 + (x - 7.5) ** 2) / 30.0)).astype(np.uint16)
    return wv.Volume(data, spacing=(1.0, 1.0, 1.0))


TF = wv.TransferFunction.from_pyvista("viridis", clim=(100.0, 1000.0), opacity=[0.0, 0.3, 0.8])


def _settings_for(feature, vol):
    """Setting fields that make a frame use ``feature`` (None: not a setting)."""
    c = np.asarray(vol.center)
    lo, hi = np.asarray(vol.bounds[0::2]), np.asarray(vol.bounds[1::2])
    return {
        "blending": dict(blending="maximum"),
        "texture": dict(interpolation="texture"),
        "stats": dict(stats=True),
        "depth": dict(blending="isosurface", isovalue=500.0, depth=True),
        "clip_planes": dict(clip_planes=[(tuple(c), (1.0, 0.0, 0.0))]),
        "crop_box": dict(crop_box=tuple(np.ravel(np.column_stack([lo, (lo + hi) / 2])))),
        "meshes": dict(meshes=[wv.Mesh(np.array([c, c + (4.0, 0, 0), c + (0, 4.0, 0)]), np.array([[0, 1, 2]]))]),
    }.get(feature)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    pytest.importorskip("zarr")
    pytest.importorskip("tensorstore")
    vol = _volume()
    path = wv.save_ome_zarr(vol, tmp_path_factory.mktemp("support") / "v.ome.zarr", chunks=8, progress=False)
    return vol, path


def _renderer(kind, scene, **kw):
    vol, path = scene
    if kind == "streamed":
        return wv.Renderer(wv.open_multiscale(path), TF, device="cpu", memory_budget="8 MiB", lod_factor=0,
                           width=W, height=H, **kw)
    return wv.Renderer(vol, TF, device="cpu", width=W, height=H, **kw)


@pytest.mark.parametrize("kind", ["in-core", "streamed"])
@pytest.mark.parametrize("feature", list(FEATURES))
def test_renderer_refuses_or_renders_each_feature(scene, kind, feature):
    vol, _ = scene
    path = paths()[kind]
    entry = path.table[feature]
    cam = wv.Camera.orbit(vol, azimuth=30.0, elevation=20.0)
    if feature == "slab":
        # no Renderer call asks for a slab (the sort-last worker's kernel does): the kernel
        # factory the path's renderer calls asks the same table
        r = _renderer(kind, scene)
        if isinstance(entry, Refused):
            with pytest.raises(ValueError, match=re.escape(path.message(config_with("slab"), ["slab"]))):
                r.source.kernel(config_with("slab"))
        r.close()
        return
    if feature in ("labels", "channels"):
        cfg = config_with(feature)
        if isinstance(entry, Refused):
            want = re.escape(path.message(cfg, [feature]))
            if kind == "streamed" and feature == "labels":  # refused when the renderer is made, before a read
                with pytest.raises(ValueError, match=want):
                    _renderer(kind, scene, labels=np.ones(vol.shape, np.uint8))
            with pytest.raises(ValueError, match=want):  # and by the frame's ask (a Channels is never multiscale)
                r = _renderer(kind, scene)
                try:
                    r.source.frame_config(cfg)
                finally:
                    r.close()
            return
        if feature == "labels":
            r = _renderer(kind, scene, labels=(vol.data > 500).astype(np.uint8))
        else:
            r = wv.Renderer(wv.Channels([vol, vol], [TF, TF]), device="cpu", width=W, height=H)
        img = r.render(cam)
        assert img.shape == (H, W, 4) and np.isfinite(img).all() and img[..., 3].max() > 0
        return
    r = _renderer(kind, scene)
    try:
        if feature == "batched":
            img = r.render_batch([cam, cam])
            assert img.shape == (2, H, W, 4)
            if isinstance(entry, Instead):  # one launch per camera: each the single frame
                assert np.array_equal(img[0], r.render(cam)) and np.array_equal(img[1], img[0])
            return
        kw = _settings_for(feature, vol)
        if isinstance(entry, Refused):
            with pytest.raises(ValueError, match=re.escape(path.message(r.config(**kw), [feature]))):
                r.render_device(cam, **kw)
            return
        img = r.render(cam, **kw)
        assert img.shape == (H, W, 4) and np.isfinite(img).all() and img[..., 3].max() > 0
        if isinstance(entry, Instead) and feature == "texture":  # sampled exactly instead
            assert np.array_equal(img, r.render(cam, **{**kw, "interpolation": "exact"}))
    finally:
        r.close()


def test_the_streamed_table_is_what_the_stream_refuses():
    # the declared entries, so a change to them is a change to this test too
    t = paths()["streamed"].table
    assert {f for f, e in t.items() if isinstance(e, Refused)} == {"labels", "channels", "slab"}
    assert {f for f, e in t.items() if isinstance(e, Instead)} == {"texture", "batched"}
