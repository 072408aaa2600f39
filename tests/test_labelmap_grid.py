"""``wv.LabelMap(array)`` over a CT (issue #29 item 12): docs/labels.md documents "an integer array
on the CT's grid"; it used to be refused with "resample it onto the volume first"."""

import numpy as np
import pytest

import warpvol as wv


@pytest.fixture(scope="module")
def ct():
    return wv.Volume(np.linspace(-1000, 1500, 12 * 10 * 8, dtype=np.float32).reshape(12, 10, 8),
                     spacing=(0.7, 0.9, 2.5), origin=(-40.0, 12.0, 700.0))


def seg_of(ct):
    return (np.asarray(ct.data) > 300).astype(np.uint8) + (np.asarray(ct.data) > 1000)


def test_a_label_map_made_from_an_array_takes_the_volume_grid(ct):
    seg = seg_of(ct)
    lm = wv.LabelMap(seg)
    kw = dict(width=16, height=16, device="cpu")
    img = wv.render(ct, "ct-bone", labels=lm, **kw)
    assert lm.adopts_grid
    assert np.array_equal(img, wv.render(ct, "ct-bone", labels=seg, **kw))  # what labels=array draws
    assert not np.array_equal(img, wv.render(ct, "ct-bone", **kw))  # and the labels do show
    r = wv.Renderer(ct, "ct-bone", labels=lm, **kw)
    assert np.array_equal(r.layers.labels.volume.spacing, ct.spacing)
    assert np.array_equal(r.layers.labels.volume.origin, ct.origin)
    assert r.layers.labels.data is lm.data  # placed without a copy of the labels
    r.set_labels(lm.hide(2))  # the changed copies keep adopting the grid
    assert r.layers.labels.hidden == {2} and np.array_equal(r.layers.labels.volume.origin, ct.origin)


def test_a_label_map_of_another_shape_or_grid_is_refused_with_the_right_fix(ct):
    seg = seg_of(ct)
    shapes = r"shape \(z, y, x\) \(12, 10, 7\)\) is not on the volume's grid \(shape \(12, 10, 8\)\)"
    with pytest.raises(ValueError, match=shapes):
        wv.Renderer(ct, "ct-bone", labels=wv.LabelMap(seg[:, :, :-1]), device="cpu")
    placed = wv.LabelMap(seg, spacing=(1.0, 1.0, 1.0))  # a grid of its own: kept, and checked
    assert not placed.adopts_grid
    with pytest.raises(ValueError, match="give the labels as an array .* else resample them"):
        wv.Renderer(ct, "ct-bone", labels=placed, device="cpu")
    own = wv.LabelMap(wv.Volume(seg, spacing=ct.spacing, origin=ct.origin))
    assert not own.adopts_grid
    wv.Renderer(ct, "ct-bone", labels=own, device="cpu")  # a Volume on the CT's grid is taken
