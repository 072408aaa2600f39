"""RenderSettings: one validated object; every value that reaches a kernel fits its type there."""

import dataclasses

import numpy as np
import pytest

import warpvol as wv
from warpvol.conventions import DEFAULT_ERT


def test_defaults_live_in_one_place_and_are_pyvistas():
    s = wv.RenderSettings()
    assert (s.lighting.ambient, s.lighting.diffuse, s.lighting.specular, s.lighting.specular_power) == (
        0.1, 0.7, 0.2, 10.0)
    assert s.early_termination == DEFAULT_ERT and s.skip == "auto" and s.block_size == 4
    assert s.pixel == "float32" and s.step is None
    assert s.step_for((0.5, 0.8, 2.0)) == 0.25, "default step: half the smallest spacing"
    r = wv.Renderer(wv.Volume(np.zeros((3, 3, 3), np.float32)), "gray-ramp", device="cpu")
    assert r.settings == s


def test_settings_are_frozen_hashable_and_replace_validates():
    s = wv.RenderSettings(width=64, height=32)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.width = 5
    assert hash(s) == hash(wv.RenderSettings(width=64, height=32))
    t = s.replace(ambient=0.3, light_direction=[0, 0, 2], isovalue=[1, 2], window=np.array([0.0, 1.0]))
    assert t.lighting.ambient == 0.3 and t.lighting.direction == (0.0, 0.0, 1.0)
    assert t.isovalue == (1.0, 2.0) and t.window == (0.0, 1.0)
    assert s.lighting.ambient == 0.1, "replace copies"
    with pytest.raises(TypeError, match="unknown render setting.*opacity_unit_distanc.*valid names are"):
        s.replace(opacity_unit_distanc=2.0)


def test_auto_skip_comes_from_the_blend_mode_registry():
    for name, mode in wv.march.BLEND_MODES.items():
        iso = {"isovalue": 0.5} if name == "isosurface" else {}
        s = wv.RenderSettings(blending=name, **iso)
        assert s.resolved_skip == mode.auto_skip
        assert s.config().skip == mode.auto_skip
    assert wv.RenderSettings(skip="euclidean").config().skip == "euclidean"


@pytest.mark.parametrize(("field", "value", "message"), [
    ("max_samples", 2**32 + 5, r"max_samples must be an integer in 1\.\.2147483647"),
    ("max_samples", 0, "max_samples must be an integer"),
    ("seed", 2**31, "seed must be an integer in 0..2147483647"),
    ("seed", -1, "seed must be an integer in 0..2147483647"),
    ("block_size", 17, "block_size must be an integer in 2..16"),
    ("block_size", 4.0, "block_size must be an integer"),
    ("width", 2**31, "width must be an integer"),
    ("step", 1e39, "step must be a finite number"),
    ("early_termination", 1.5, "early_termination must be a finite number in"),
    ("early_termination", 0.0, "early_termination must be a finite number in"),
    ("window", (1.0, 0.0), "window must be"),
    ("window", (0.0, 1e39), r"window\[1\] must be a finite number"),
    ("gradient_opacity", (2.0, 2.0), "gradient_opacity must be"),
    ("isovalue", [1, 2, 3, 4, 5], "isovalue must be 1 to 4"),
    ("isovalue", 1e39, "isovalue must be a finite number"),
    ("background", (0, 0, 2), "background must be"),
    ("background", "no-such-colour", "not a colour name"),
    ("pixel", "float16", "unknown pixel 'float16'; valid values are float32, uint8"),
    ("skip", "octree", "unknown skip 'octree'; valid values are auto, none, block, chebyshev, anisotropic"),
    ("shade", "yes", "shade must be True or False"),
    ("ambient", -0.1, "ambient must be a finite number in"),
    ("specular_power", 0.0, "specular_power must be a finite number in"),
    ("light_direction", (0, 0, 0), "light_direction must be a finite non-zero vector"),
])
def test_values_that_would_wrap_or_overflow_in_a_kernel_are_refused(field, value, message):
    with pytest.raises(ValueError, match=message):
        wv.RenderSettings().replace(**{field: value})


def test_wide_image_overflowing_int32_indexing_is_refused():
    with pytest.raises(ValueError, match="over the 2\\*\\*31 - 1"):
        wv.RenderSettings(width=65536, height=65536)


def test_isosurface_needs_an_isovalue():
    with pytest.raises(ValueError, match="isosurface' needs isovalue"):
        wv.RenderSettings(blending="isosurface")


def test_opacity_unit_distance_is_applied_not_dropped():
    """render(volume, opacity_unit_distance=...) without a preset or cmap used to ignore it."""
    vol = wv.Volume(np.linspace(0, 1, 6**3, dtype=np.float32).reshape(6, 6, 6))
    a = wv.render(vol, width=8, height=8, device="cpu", interpolation="exact")
    b = wv.render(vol, width=8, height=8, device="cpu", interpolation="exact", opacity_unit_distance=0.1)
    assert b[..., 3].max() > a[..., 3].max() + 0.01, "a shorter unit distance makes the same scene more opaque"
    tf = wv.TransferFunction.preset("gray-ramp", value_range=(0, 1), opacity_unit_distance=2.0)
    with pytest.raises(ValueError, match="conflicts with the transfer function's own 2 mm"):
        wv.render(vol, tf, width=8, height=8, device="cpu", opacity_unit_distance=0.5)


def test_renderer_keyword_defaults_become_its_settings():
    vol = wv.Volume(np.zeros((3, 3, 3), np.float32))
    r = wv.Renderer(vol, "gray-ramp", device="cpu", skip="anisotropic", block_size=2, width=16, pixel="uint8")
    assert (r.skip, r.block_size, r.settings.width, r.settings.pixel) == ("anisotropic", 2, 16, "uint8")
    img = r.render()
    assert img.shape == (512, 16, 4) and img.dtype == np.uint8
    with pytest.raises(TypeError, match="settings must be a warpvol.RenderSettings"):
        r.render(settings={"width": 4})


def test_the_sub_objects_hold_what_their_consumer_reads_and_are_its_cache_key():
    """appearance keys the kernel's property struct, skipping the skip maps: a field outside
    one leaves it equal (the cache hits), a field inside changes it (the cache misses)."""
    s = wv.RenderSettings()
    for change in (dict(width=8), dict(jitter=True), dict(blending="maximum"), dict(skip="block"), dict(step=0.3)):
        assert s.replace(**change).appearance == s.appearance, change
    for change in (dict(ambient=0.3), dict(window=(0.0, 1.0)), dict(early_termination=0.5), dict(background=None),
                   dict(gradient_opacity=(0.0, 1.0)), dict(isovalue=1.0)):
        assert s.replace(**change).appearance != s.appearance, change
    for f in dataclasses.fields(s.appearance):  # nothing in it that is not a setting, unchanged
        assert getattr(s.appearance, f.name) == getattr(s, f.name)
    # Blendings sharing an occupancy rule share maps; a field the rule does not read stays out.
    opacity = [b for b, m in wv.march.BLEND_MODES.items() if m.occupancy.name == "opacity"]
    assert len({s.replace(blending=b).skipping for b in opacity}) == 1 and len(opacity) > 1
    assert s.replace(window=(0.0, 1.0), isovalue=2.0).skipping == s.skipping
    avg = s.replace(blending="average")
    assert avg.replace(window=(0.0, 1.0)).skipping != avg.skipping
    assert s.replace(block_size=8).skipping != s.skipping
    assert s.output == wv.settings.Output(512, 512, "float32") and s.output.shape == (512, 512)


def test_the_renderer_rebuilds_only_on_a_cache_key_change(monkeypatch):
    import warpvol.renderer
    from warpvol.skipmaps import SkipMaps

    calls = {"property": 0, "maps": 0}
    fill, update = warpvol.renderer.property_params, SkipMaps.update

    def counted_fill(*a, **k):
        calls["property"] += 1
        return fill(*a, **k)

    def counted_update(self, *a, **k):
        calls["maps"] += 1
        return update(self, *a, **k)

    monkeypatch.setattr(warpvol.renderer, "property_params", counted_fill)
    monkeypatch.setattr(SkipMaps, "update", counted_update)
    vol = wv.Volume(np.linspace(0, 1, 6**3, dtype=np.float32).reshape(6, 6, 6))
    r = wv.Renderer(vol, "gray-ramp", device="cpu", width=8, height=8, skip="chebyshev")
    expected = {"property": 0, "maps": 0}
    for kw, rebuilt in [({}, ("property", "maps")), (dict(width=6), ()), (dict(blending="additive"), ()),
                        (dict(window=(0.2, 0.9)), ("property",)), (dict(blending="average"), ("property", "maps")),
                        (dict(blending="average", window=(0.2, 0.9)), ("property", "maps")),
                        (dict(blending="average", window=(0.2, 0.9), ambient=0.5), ("property",)),
                        (dict(blending="average", window=(0.2, 0.9), ambient=0.5, step=0.3), ("property",))]:
        r.render(**kw)
        for k in rebuilt:
            expected[k] += 1
        assert calls == expected, kw


def test_dtype_is_a_deprecated_alias_of_pixel():
    with pytest.warns(DeprecationWarning, match="dtype= is now pixel=") as w:
        s = wv.RenderSettings(dtype="uint8")
    assert w[0].filename == __file__, "the warning points at the caller"
    assert s == wv.RenderSettings(pixel="uint8")
    with pytest.warns(DeprecationWarning):
        assert wv.RenderSettings().replace(dtype="uint8") == s
    with pytest.warns(DeprecationWarning, match="RenderSettings.dtype is now RenderSettings.pixel"):
        assert s.dtype == "uint8"
    vol = wv.Volume(np.zeros((3, 3, 3), np.float32))
    with pytest.warns(DeprecationWarning):
        assert wv.render(vol, "gray-ramp", width=4, height=4, device="cpu", dtype="uint8").dtype == np.uint8
    with pytest.warns(DeprecationWarning), pytest.raises(ValueError, match="not both"):
        wv.RenderSettings(pixel="float32", dtype="uint8")
    with pytest.warns(DeprecationWarning, match="warpvol.PIXELS"):
        assert wv.DTYPES == wv.PIXELS == ("float32", "uint8")
    assert wv.march.ShadeParams is wv.march.PropertyParams
    import warpvol.march.registry
    import warpvol.modes.registry

    assert warpvol.march.registry.BLEND_MODES is warpvol.modes.registry.BLEND_MODES
