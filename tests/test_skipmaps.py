"""Tests for warpvol.skipmaps: block min/max, conservative occupancy and distance maps."""

import numpy as np
import pytest
import warp as wp
from scipy.ndimage import distance_transform_cdt, gaussian_filter

from warpvol import skipmaps
from warpvol.modes.registry import BLEND_MODES
from warpvol.transfer import LUT_SIZE, TransferFunction, check_float32_domain
from warpvol.volume import Volume

#: Registered blendings by occupancy rule.
OPACITY_BLENDINGS = [b for b, m in BLEND_MODES.items() if m.occupancy is skipmaps.OPACITY_RULE]
RANGE_BLENDINGS = [b for b, m in BLEND_MODES.items() if m.occupancy is not skipmaps.OPACITY_RULE]

wp.config.log_level = wp.LOG_WARNING
wp.init()

DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])


# -- brute-force references -----------------------------------------------------------------
def expected_chebyshev(occ):
    if not occ.any():
        return np.full(occ.shape, 255, np.uint8)
    return np.minimum(distance_transform_cdt(~occ, metric="chessboard"), 255).astype(np.uint8)


def brute_aniso(occ):
    occupied = np.argwhere(occ)  # (k, 3) in (z, y, x)
    out = np.full((8, *occ.shape), 255, np.uint8)
    for o in range(8):
        # octant bit 0 = x < 0, bit 1 = y < 0, bit 2 = z < 0; s in (z, y, x) order
        s = np.array([-1 if o & 4 else 1, -1 if o & 2 else 1, -1 if o & 1 else 1])
        for b in np.ndindex(occ.shape):
            best = 255
            for c in occupied:
                diff = c - np.array(b)
                if np.all(s * diff >= 0):
                    best = min(best, int(np.abs(diff).max()))
            out[(o, *b)] = best
    return out


def brute_minmax(v, B):
    nb = [-(-n // B) for n in v.shape]
    mn = np.full(nb, np.inf, np.float32)
    mx = np.full(nb, -np.inf, np.float32)
    for b in np.ndindex(*nb):
        sl = tuple(slice(max(i * B - 1, 0), min((i + 1) * B, n - 1) + 1) for i, n in zip(b, v.shape))
        sub = v[sl]
        sub = sub[~np.isnan(sub)]
        if sub.size:
            mn[b], mx[b] = sub.min(), sub.max()
    return mn, mx


def cell_ranges(v):
    """(min, max) over the 8 corners of the trilinear cell whose lower corner is each voxel."""
    idx = [(np.arange(n), np.minimum(np.arange(n) + 1, n - 1)) for n in v.shape]
    corners = [v[np.ix_(iz, iy, ix)] for iz in idx[0] for iy in idx[1] for ix in idx[2]]
    return np.min(corners, axis=0).astype(np.float64), np.max(corners, axis=0).astype(np.float64)


def cells_to_blocks(need, B):
    """A block needs occupancy if any cell with its lower corner in the block does."""
    nb = [-(-n // B) for n in need.shape]
    padded = np.zeros([n * B for n in nb], bool)
    padded[: need.shape[0], : need.shape[1], : need.shape[2]] = need
    return padded.reshape(nb[0], B, nb[1], B, nb[2], B).any(axis=(1, 3, 5))


def lut_alpha_reachable(tf, vmin, vmax, margin=0):
    """Whether any LUT entry that values in [vmin, vmax] touch (± margin entries) has alpha > 0."""
    lo, hi = tf.domain
    n = LUT_SIZE
    prefix = np.concatenate(([0], np.cumsum(tf.lut()[:, 3] > 0)))

    def x(v):
        return np.clip((v - lo) / (hi - lo) * (n - 1), 0, n - 1)

    i_lo = np.clip(np.floor(x(vmin)).astype(int) - margin, 0, n - 1)
    i_hi = np.clip(np.ceil(x(vmax)).astype(int) + margin, 0, n - 1)
    return prefix[i_hi + 1] - prefix[i_lo] > 0


def documented_opacity_occupancy(tf, bmin, bmax):
    """The opacity rule as documented, in NumPy float32: a block is occupied iff an entry of the
    table from one below ``floor(x(min))`` to one above ``ceil(x(max))`` has alpha > 0, where
    ``x(v) = (v - lo) * scale`` is the renderer's table position in float32 (same operations,
    same rounding). The one entry each side is the safety margin."""
    lo, hi = (np.float32(v) for v in check_float32_domain(tf))
    n = LUT_SIZE
    scale = np.float32((n - 1) / (float(hi) - float(lo)))

    def x(v):
        return np.clip((np.asarray(v, np.float32) - lo) * scale, np.float32(0), np.float32(n - 1))

    prefix = np.concatenate(([0], np.cumsum(tf.lut()[:, 3] > 0)))
    i_lo = np.clip(np.floor(x(bmin)).astype(np.int64) - 1, 0, n - 1)
    i_hi = np.clip(np.ceil(x(bmax)).astype(np.int64) + 1, 0, n - 1)
    return (prefix[i_hi + 1] - prefix[i_lo] > 0) & (np.asarray(bmin) <= np.asarray(bmax))


def smooth_volume(rng, shape, sigma=2.0, scale=1000.0):
    v = gaussian_filter(rng.normal(size=shape), sigma)
    v = (v - v.min()) / (v.max() - v.min())
    return (scale * v).astype(np.float32)


def random_tf(rng, lo, hi):
    k = int(rng.integers(3, 8))
    xs = np.unique(np.round(rng.uniform(lo, hi, k), 3))
    alphas = rng.uniform(0.0, 1.0, xs.size)
    alphas[rng.random(xs.size) < 0.5] = 0.0  # zero stretches
    return TransferFunction([(lo, (0, 0, 0)), (hi, (1, 1, 1))], list(zip(xs, alphas)))


def threshold_tf(lo, start, hi):
    return TransferFunction([(lo, (0, 0, 0)), (hi, (1, 1, 1))], [(lo, 0.0), (start, 0.0), (hi, 1.0)])


# -- Chebyshev distance ---------------------------------------------------------------------
@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("shape", [(8, 8, 8), (5, 9, 13), (13, 4, 7), (1, 1, 40), (40, 1, 1), (1, 40, 1)])
@pytest.mark.parametrize("density", [0.01, 0.1, 0.5])
def test_chebyshev_matches_scipy_random(device, shape, density):
    rng = np.random.default_rng(hash((shape, density)) % 2**32)
    occ = rng.random(shape) < density
    np.testing.assert_array_equal(skipmaps.chebyshev_distance_map(occ, device=device), expected_chebyshev(occ))


@pytest.mark.parametrize("device", DEVICES)
def test_chebyshev_special_masks(device):
    shape = (6, 7, 9)
    empty = np.zeros(shape, bool)
    np.testing.assert_array_equal(skipmaps.chebyshev_distance_map(empty, device=device), 255)
    np.testing.assert_array_equal(skipmaps.chebyshev_distance_map(~empty, device=device), 0)
    single = empty.copy()
    single[2, 5, 1] = True
    got = skipmaps.chebyshev_distance_map(single, device=device)
    z, y, x = np.indices(shape)
    np.testing.assert_array_equal(got, np.maximum(np.maximum(abs(z - 2), abs(y - 5)), abs(x - 1)))
    # 0/1 integers are accepted as well as bool
    np.testing.assert_array_equal(skipmaps.chebyshev_distance_map(single.astype(np.int32), device=device), got)


@pytest.mark.parametrize("device", DEVICES)
def test_chebyshev_saturates(device):
    line = np.zeros((1, 1, 600), bool)
    line[0, 0, 0] = True
    np.testing.assert_array_equal(
        skipmaps.chebyshev_distance_map(line, device=device)[0, 0], np.minimum(np.arange(600), 255)
    )
    plane = np.zeros((1, 300, 300), bool)
    plane[0, 0, 0] = True
    y, x = np.indices((300, 300))
    np.testing.assert_array_equal(
        skipmaps.chebyshev_distance_map(plane, device=device)[0], np.minimum(np.maximum(y, x), 255)
    )
    column = np.zeros((300, 1, 1), bool)
    column[-1] = True
    np.testing.assert_array_equal(
        skipmaps.chebyshev_distance_map(column, device=device)[:, 0, 0], np.minimum(299 - np.arange(300), 255)
    )


# -- anisotropic maps -----------------------------------------------------------------------
@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("shape,density", [((4, 5, 6), 0.05), ((6, 3, 7), 0.15), ((5, 5, 5), 0.02), ((1, 4, 9), 0.2)])
def test_anisotropic_matches_brute_force(device, shape, density):
    rng = np.random.default_rng(hash((shape, density)) % 2**32)
    occ = rng.random(shape) < density
    got = skipmaps.anisotropic_distance_maps(occ, device=device)
    assert got.shape == (8, *shape) and got.dtype == np.uint8
    np.testing.assert_array_equal(got, brute_aniso(occ))


@pytest.mark.parametrize("device", DEVICES)
def test_anisotropic_octant_convention_and_saturation(device):
    line = np.zeros((1, 1, 300), bool)
    line[0, 0, 0] = True
    got = skipmaps.anisotropic_distance_maps(line, device=device)[:, 0, 0]
    expect_neg_x = np.minimum(np.arange(300), 255)  # rays going -x see the block at x = 0
    expect_pos_x = np.full(300, 255)
    expect_pos_x[0] = 0
    for o in range(8):
        np.testing.assert_array_equal(got[o], expect_neg_x if o & 1 else expect_pos_x)
    assert (skipmaps.anisotropic_distance_maps(np.zeros((2, 3, 4), bool), device=device) == 255).all()
    assert (skipmaps.anisotropic_distance_maps(np.ones((2, 3, 4), bool), device=device) == 0).all()


# -- block min/max --------------------------------------------------------------------------
@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("B", [2, 3, 4, 8])
def test_block_minmax_matches_brute_force(device, B):
    rng = np.random.default_rng(B)
    v = rng.normal(size=(11, 7, 13)).astype(np.float32)
    v[rng.random(v.shape) < 0.1] = np.nan
    v[: B + 2, : B + 2, : B + 2] = np.nan  # at least one all-NaN block
    bmin, bmax = skipmaps.block_minmax(wp.array(v, dtype=wp.float32, device=device), B)
    assert bmin.shape == tuple(-(-n // B) for n in v.shape) and str(bmin.device) == device
    emin, emax = brute_minmax(v, B)
    np.testing.assert_array_equal(bmin.numpy(), emin)
    np.testing.assert_array_equal(bmax.numpy(), emax)
    assert bmin.numpy()[0, 0, 0] == np.inf and bmax.numpy()[0, 0, 0] == -np.inf


# -- conservative occupancy -----------------------------------------------------------------
SHAPES = [(13, 17, 11), (9, 10, 21)]


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("B", [2, 4, 5])
@pytest.mark.parametrize("seed", range(4))
def test_opacity_occupancy_is_conservative(device, B, seed):
    rng = np.random.default_rng(seed)
    v = smooth_volume(rng, SHAPES[seed % 2])
    tf = random_tf(rng, rng.uniform(0, 400), rng.uniform(600, 1000))
    cmin, cmax = cell_ranges(v)
    need = cells_to_blocks(lut_alpha_reachable(tf, cmin, cmax), B)
    bmin, bmax = brute_minmax(v, B)
    for blending in OPACITY_BLENDINGS:
        occ = skipmaps.occupancy_map(Volume(v), tf, B, blending, device=device)
        assert occ.dtype == np.bool_ and occ.shape == need.shape
        assert not (need & ~occ).any()
        # Exactly the documented rule: no more margin than one table entry, and no less.
        np.testing.assert_array_equal(occ, documented_opacity_occupancy(tf, bmin, bmax))
    # Not trivially all-occupied: blocks whose apron range is clearly transparent are skipped.
    np.testing.assert_array_equal(occ[~lut_alpha_reachable(tf, bmin, bmax, margin=2)], False)


@pytest.mark.parametrize("device", DEVICES)
def test_opacity_occupancy_keeps_one_lut_entry_of_margin(device):
    """Blocks of one value each, at and around the last transparent entry of a sharp step.

    Over the domain 0..4095 the table has one entry per data unit (x(v) = v exactly): entry 2000
    is the last with alpha 0, entry 2001 has 0.5. With one entry of margin a block of values up to
    v is occupied iff ceil(v) + 1 >= 2001, i.e. v > 1999; a margin one entry smaller would leave
    the blocks at 1999.5 and 2000 empty, one larger would occupy the block at 1999. The mirrored
    step checks the lower side: floor(v) - 1 <= 2000, i.e. v < 2002.
    """
    values = np.array([1998.0, 1999.0, 1999.5, 2000.0, 2000.5, 2001.0, 2001.5, 2002.0, 2003.0], np.float32)
    grid = wp.array(values.reshape(1, 1, -1), dtype=wp.float32, device=device)
    step_up = TransferFunction([(0, (1, 1, 1)), (4095, (1, 1, 1))], [(0, 0.0), (2000, 0.0), (2001, 0.5), (4095, 0.5)])
    step_down = TransferFunction([(0, (1, 1, 1)), (4095, (1, 1, 1))], [(0, 0.5), (2000, 0.5), (2001, 0.0), (4095, 0.0)])
    for tf, expected in ((step_up, values > 1999), (step_down, values < 2002)):
        lut = tf.lut()[:, 3]
        assert lut[2000] == 0 and lut[2001] == 0.5 or lut[2000] == 0.5 and lut[2001] == 0, "steps on the grid"
        occ = skipmaps.occupancy_from_minmax(grid, grid, tf, skipmaps.OPACITY_RULE).numpy()[0, 0].astype(bool)
        np.testing.assert_array_equal(occ, expected)
        np.testing.assert_array_equal(occ, documented_opacity_occupancy(tf, values, values))


@pytest.mark.parametrize("device", DEVICES)
def test_opacity_occupancy_threshold_skips_blocks(device):
    v = smooth_volume(np.random.default_rng(7), (24, 20, 28))
    tf = threshold_tf(0.0, 700.0, 1000.0)
    occ = skipmaps.occupancy_map(Volume(v), tf, 4, device=device)
    cmin, cmax = cell_ranges(v)
    need = cells_to_blocks(lut_alpha_reachable(tf, cmin, cmax), 4)
    assert need.any() and not need.all()
    assert not (need & ~occ).any()
    assert 0 < occ.mean() < 0.9


#: What each range rule keeps (the rule, from block or cell min a and max b) and the data quantiles
#: of a window that leaves some blocks outside. A new rule needs its line here.
RANGE_RULES = {
    "maximum": ((0.7, 0.9), lambda a, b, lo, hi, isos, m: b >= lo - m),
    "minimum": ((0.1, 0.3), lambda a, b, lo, hi, isos, m: a <= hi + m),
    "window": ((0.4, 0.6), lambda a, b, lo, hi, isos, m: (b >= lo - m) & (a <= hi + m)),
    "iso": ((0.05, 0.95), lambda a, b, lo, hi, isos, m: np.any([(a <= i + m) & (i - m <= b) for i in isos], axis=0)),
}


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("blending", RANGE_BLENDINGS)
@pytest.mark.parametrize("seed", range(3))
def test_window_and_iso_occupancy_is_conservative(device, blending, seed):
    rng = np.random.default_rng(100 + seed)
    v = smooth_volume(rng, SHAPES[seed % 2])
    B = int(rng.choice([2, 3, 4]))
    name = BLEND_MODES[blending].occupancy.name
    assert name in RANGE_RULES, f"occupancy rule {name!r} of {blending!r} has no expectation in this test"
    # Windows and isovalues from the data's quantiles, so that some blocks fall outside.
    q, keeps = RANGE_RULES[name]
    lo, hi = np.quantile(v, q)
    tf = threshold_tf(lo, (lo + hi) / 2, hi)
    isos = list(np.quantile(v, rng.uniform(0.3, 0.7, int(rng.integers(1, 5)))))
    cmin, cmax = cell_ranges(v)
    bmin, bmax = (a.astype(np.float64) for a in brute_minmax(v, B))
    eps = 1e-3

    def rule(a, b, margin):
        return keeps(a, b, lo, hi, isos, margin)

    occ = skipmaps.occupancy_map(Volume(v), tf, B, blending, isovalue=isos, device=device)
    need = cells_to_blocks(rule(cmin, cmax, 0.0), B)
    assert not (need & ~occ).any()
    np.testing.assert_array_equal(occ[~rule(bmin, bmax, eps)], False)
    assert (~occ).any(), "test volume should leave some blocks empty"


@pytest.mark.parametrize("device", DEVICES)
def test_occupancy_edge_cases(device):
    v = np.full((8, 8, 8), 500.0, np.float32)
    v[:5] = np.nan  # blocks 0 and 1 along z (apron reaches voxel 4) are all NaN with B = 2
    tf = TransferFunction([(0, (0, 0, 0)), (1000, (1, 1, 1))], [(0, 0.0), (1000, 1.0)])  # alpha > 0 above 0
    for blending in (b for b, m in BLEND_MODES.items() if m.occupancy is not skipmaps.ISO_RULE):
        occ = skipmaps.occupancy_map(v, tf, 2, blending, device=device)
        assert not occ[:2].any() and occ[2:].all()
    occ = skipmaps.occupancy_map(v, None, 2, "isosurface", isovalue=500.0, device=device)
    assert not occ[:2].any() and occ[2:].all()
    # An isovalue equal to a constant region's value rounded by texture filtering still hits.
    occ = skipmaps.occupancy_map(v, None, 2, "isosurface", isovalue=500.0002, device=device)
    assert occ[2:].all()
    assert not skipmaps.occupancy_map(v, None, 2, "isosurface", isovalue=[100.0, 900.0], device=device).any()
    # Clamping: values far below the domain take the LUT's first entry.
    below = np.full((4, 4, 4), -1e6, np.float32)
    assert not skipmaps.occupancy_map(below, threshold_tf(0.0, 500.0, 1000.0), 2, device=device).any()
    opaque_low = TransferFunction([(0, (0, 0, 0)), (1, (1, 1, 1))], [(0, 0.5), (1, 0.0)])
    assert skipmaps.occupancy_map(below, opaque_low, 2, device=device).all()


# -- SkipMaps -------------------------------------------------------------------------------
@pytest.mark.parametrize("device", DEVICES)
def test_skipmaps_update(device):
    v = smooth_volume(np.random.default_rng(3), (20, 18, 22))
    maps = skipmaps.SkipMaps(Volume(v), block_size=4, device=device)
    assert maps.shape == (5, 5, 6) and maps.block_size == 4
    bmin = maps.bmin
    for start in (300.0, 800.0):
        tf = threshold_tf(0.0, start, 1000.0)
        maps.update(tf, "composite", anisotropic=True)
        assert maps.bmin is bmin
        occ = maps.occupied.numpy().astype(bool)
        assert str(maps.occupied.device) == device and maps.distance.dtype == wp.uint8
        np.testing.assert_array_equal(occ, skipmaps.occupancy_map(v, tf, 4, device=device))
        np.testing.assert_array_equal(maps.distance.numpy(), expected_chebyshev(occ))
        np.testing.assert_array_equal(maps.aniso.numpy(), skipmaps.anisotropic_distance_maps(occ, device=device))
    maps.update(None, "isosurface", isovalue=[250.0, 750.0])
    assert maps.aniso is None and maps.distance.shape == maps.shape


# -- validation -----------------------------------------------------------------------------
def test_occupancy_map_rejects_unknown_blending():
    tf = threshold_tf(0.0, 0.5, 1.0)
    with pytest.raises(ValueError) as err:
        skipmaps.occupancy_map(np.zeros((4, 4, 4)), tf, 4, "mip", device="cpu")
    for name in (*BLEND_MODES, "'mip'"):
        assert name in str(err.value)


@pytest.mark.parametrize("bad", [1, 17, 0, -4, 2.5, "4", True, None])
def test_rejects_bad_block_size(bad):
    tf = threshold_tf(0.0, 0.5, 1.0)
    with pytest.raises(ValueError, match="block_size") as err:
        skipmaps.occupancy_map(np.zeros((4, 4, 4)), tf, bad, device="cpu")
    assert repr(bad) in str(err.value)
    with pytest.raises(ValueError, match="block_size"):
        skipmaps.block_minmax(wp.zeros((4, 4, 4), dtype=wp.float32, device="cpu"), bad)


def test_rejects_bad_isovalues_and_masks():
    v = np.zeros((4, 4, 4))
    with pytest.raises(ValueError, match="isovalue"):
        skipmaps.occupancy_map(v, None, 2, "isosurface", device="cpu")
    with pytest.raises(ValueError, match="isovalue"):
        skipmaps.occupancy_map(v, None, 2, "isosurface", isovalue=[1, 2, 3, 4, 5], device="cpu")
    with pytest.raises(ValueError, match="isovalue"):
        skipmaps.occupancy_map(v, None, 2, "isosurface", isovalue=float("nan"), device="cpu")
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        skipmaps.chebyshev_distance_map(np.zeros((4, 4), bool), device="cpu")
    with pytest.raises(ValueError, match="0 and 1"):
        skipmaps.anisotropic_distance_maps(np.full((2, 2, 2), 2), device="cpu")
    with pytest.raises(TypeError, match="float32"):
        skipmaps.block_minmax(wp.zeros((4, 4, 4), dtype=wp.float64, device="cpu"), 2)
    assert skipmaps.occupancy_mode("average") == skipmaps.WINDOW
    assert skipmaps.occupancy_mode("additive") == skipmaps.OPACITY
