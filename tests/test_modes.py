"""The mode registry (warpvol/modes): every registered mode keeps its contract.

Each test is generated from the registry's keys (as vispy and napari generate theirs), so a new
mode file is tested by every test here the moment it registers.
"""

import inspect
import types
from pathlib import Path

import numpy as np
import pytest

import warpvol as wv
from warpvol import modes
from warpvol.modes.registry import BLEND_MODES, DRR_MODES, MAP_BUILDERS, SKIP_MODES, BlendMode, SkipMode

BLENDS = tuple(BLEND_MODES)
SKIPPING = tuple(name for name, m in SKIP_MODES.items() if m.build is not None)


def numpy_only(fn, seen=None):
    """Names of what ``fn`` reaches beyond NumPy, plain constants and functions of its own module
    that themselves reach no further (recursively); empty when it shares no code with the kernels."""
    seen = set() if seen is None else seen
    if fn in seen:
        return []
    seen.add(fn)
    cv = inspect.getclosurevars(fn)
    bad = []
    for name, value in {**cv.globals, **cv.nonlocals}.items():
        if isinstance(value, types.ModuleType):
            if value.__name__.split(".")[0] != "numpy":
                bad.append(f"{fn.__qualname__} uses module {value.__name__}")
        elif inspect.isfunction(value):
            if value.__module__ == fn.__module__:
                bad += numpy_only(value, seen)
            elif not value.__module__.startswith("numpy"):
                bad.append(f"{fn.__qualname__} calls {value.__module__}.{value.__qualname__}")
        elif not isinstance(value, (bool, int, float, str, tuple, type(None))):
            bad.append(f"{fn.__qualname__} uses {name} ({type(value).__name__})")
    return bad


@pytest.mark.parametrize("name", BLENDS)
def test_blend_reference_shares_no_code_with_the_kernels(name):
    """A mode's reference lives beside its kernel code but may use NumPy only (and what the
    reference's RayMarch hands it): the independence every kernel-vs-reference test rests on."""
    assert numpy_only(BLEND_MODES[name].reference) == []


@pytest.mark.parametrize("name", sorted(MAP_BUILDERS))
def test_map_builder_reference_shares_no_code_with_the_kernels(name):
    assert numpy_only(MAP_BUILDERS[name].reference) == []


def test_the_check_catches_kernel_code():
    from warpvol.march.sampling import lut_rgba

    def leaky(ray, s):
        return lut_rgba

    assert numpy_only(leaky), "a reference reaching a wp.func must be caught"


@pytest.mark.parametrize("name", sorted(MAP_BUILDERS))
@pytest.mark.parametrize(("shape", "density"), [((5, 9, 13), 0.03), ((6, 3, 7), 0.2), ((1, 4, 9), 0.3),
                                                  ((4, 4, 4), 0.0), ((3, 2, 5), 1.0)])
def test_map_builder_matches_its_numpy_reference(device, name, shape, density):
    from warpvol.skipmaps.occupancy import mask_to_device

    rng = np.random.default_rng(hash((name, shape, density)) % 2**32)
    occ = rng.random(shape) < density
    builder = MAP_BUILDERS[name]
    got = builder.build(mask_to_device(occ, device)).numpy()
    np.testing.assert_array_equal(got, builder.reference(occ))


def test_every_mode_file_registers_one_mode():
    """warpvol/modes holds the registry and mode files only; each registers its MODE on import."""
    folder = Path(modes.__file__).parent
    names = sorted(p.stem for p in folder.glob("*.py") if p.stem not in ("__init__", "registry"))
    registered = {id(m) for m in (*BLEND_MODES.values(), *DRR_MODES.values(), *SKIP_MODES.values())}
    for name in names:
        mode = getattr(getattr(modes, name), "MODE", None)
        assert isinstance(mode, (BlendMode, SkipMode)) and id(mode) in registered, name
    assert len(names) == len(BLEND_MODES) + len(DRR_MODES) + len(SKIP_MODES)
    assert wv.BLENDINGS == BLENDS and wv.SKIPS == tuple(SKIP_MODES)


@pytest.mark.parametrize("name", BLENDS)
def test_config_keeps_only_what_the_mode_supports(name):
    mode = BLEND_MODES[name]
    cfg = wv.RenderConfig(blending=name, shade=True, gradient_opacity=True, early_termination=True, depth=True)
    assert (cfg.shade, cfg.gradient_opacity, cfg.early_termination, cfg.depth) == (
        mode.lit, mode.gradient_opacity, mode.early_termination, mode.depth)
    left_out = cfg.left_out()
    assert mode.code_path not in left_out
    assert all(m.code_path in left_out for other, m in BLEND_MODES.items() if other != name)
    iso = {"isovalue": 0.5} if mode.needs_isovalue else {}
    assert wv.RenderSettings(blending=name, **iso).config().skip == mode.auto_skip
    if mode.needs_isovalue:
        with pytest.raises(ValueError, match=f"blending='{name}' needs isovalue"):
            wv.RenderSettings(blending=name)


@pytest.mark.parametrize("name", SKIPPING)
def test_config_leaves_out_the_other_skip_modes(name):
    left_out = wv.RenderConfig(skip=name).left_out()
    assert SKIP_MODES[name].code_path not in left_out and "skip maps" not in left_out
    assert all(m.code_path in left_out for other, m in SKIP_MODES.items() if other != name and m.build)


def test_registering_twice_or_a_clashing_map_name_is_refused():
    from warpvol.modes.registry import MapBuilder, register_blend, register_skip

    with pytest.raises(ValueError, match="'composite' is already registered"):
        register_blend(BLEND_MODES["composite"])
    clash = MapBuilder("distance", lambda occ: occ, lambda occ: occ)
    with pytest.raises(ValueError, match="another map builder is already named 'distance'"):
        register_skip(SkipMode("clash", SKIP_MODES["chebyshev"].build, SKIP_MODES["chebyshev"].maps, clash))
    assert "clash" not in SKIP_MODES
    with pytest.raises(TypeError, match="takes a BlendMode"):
        register_blend("composite")


@pytest.fixture
def chebyshev_twin():
    """A skip mode of its own name that reuses the Chebyshev map and lookup (the case that used
    to raise KeyError in SkipMaps.struct), registered for one test only."""
    from warpvol.modes.chebyshev import CHEBYSHEV_MAP
    from warpvol.modes.registry import register_skip

    from warpvol.march import kernel

    base = SKIP_MODES["chebyshev"]
    mode = register_skip(SkipMode("chebyshev-twin", base.build, base.maps, CHEBYSHEV_MAP))
    yield mode
    del SKIP_MODES[mode.name]
    for cfg in [c for c in kernel.built_configs() if c.skip == mode.name]:  # no kernel of a mode that is gone
        del kernel._KERNELS[cfg]


def test_a_new_skip_mode_reusing_a_map_renders_and_shares_the_map(device, chebyshev_twin):
    rng = np.random.default_rng(4)
    data = np.zeros((12, 14, 16), np.float32)
    data[3:6, 4:9, 2:7] = rng.uniform(0.5, 1.0, (3, 5, 5))
    vol = wv.Volume(data, spacing=(1.0, 0.9, 1.2))
    tf = wv.TransferFunction([(0, (1, 1, 1)), (1, (1, 1, 1))], [(0, 0.0), (0.3, 0.0), (1, 0.8)])
    r = wv.Renderer(vol, tf, device=device, interpolation="exact", width=16, height=12)
    cam = wv.Camera.orbit(vol, azimuth=30, elevation=20)
    base = r.render(cam, skip="chebyshev", stats=True)
    steps = r.stats.mean_steps
    maps = r._skipmaps[4]
    built = maps.built["distance"]
    twin = r.render(cam, skip=chebyshev_twin.name, stats=True)
    np.testing.assert_array_equal(twin, base)
    assert r.stats.mean_steps == steps
    assert maps.built["distance"] is built, "one map for both modes, not rebuilt"
