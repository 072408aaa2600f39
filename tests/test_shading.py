"""Shading, isosurfaces and kernel specialisation (issue #4)."""

import numpy as np
import pytest
from conftest import on_lut_grid

import warpvol as wv
from warpvol.march import RenderConfig, built_configs, get_kernel

N, R = 40, 13.0  # sphere of radius R voxels in an N³ grid


def sphere(spacing=(1.0, 1.0, 1.0)):
    """Signed distance to a sphere of R mm (positive inside), sampled on an N³ grid."""
    sp = np.asarray(spacing)
    z, y, x = np.indices((N, N, N)).astype(np.float64)
    c = (N - 1) / 2
    r = np.sqrt(((x - c) * sp[0]) ** 2 + ((y - c) * sp[1]) ** 2 + ((z - c) * sp[2]) ** 2)
    return wv.Volume((R - r).astype(np.float32), spacing=spacing), c * sp


WHITE = wv.TransferFunction([(-50, (1, 1, 1)), (50, (1, 1, 1))], [(-50, 0.0), (0, 0.0), (1, 1.0), (50, 1.0)])


def analytic_hits(cam, width, height, centre, radius):
    """Ray–sphere intersections: (hit mask, distance along the ray, unit normal) per pixel."""
    o, d = cam.rays(width, height)
    oc = o - centre
    b = np.sum(oc * d, axis=-1)
    disc = b * b - (np.sum(oc * oc, axis=-1) - radius**2)
    hit = disc > 0
    t = -b - np.sqrt(np.where(hit, disc, 0))
    p = o + d * t[..., None]
    return hit, t, (p - centre) / radius, d


@pytest.mark.parametrize("interpolation", ["exact", "texture"])
def test_isosurface_hits_the_analytic_sphere(device, interpolation):
    vol, centre = sphere()
    cam = wv.Camera.orbit(vol, azimuth=20, elevation=15, zoom=1.5)
    r = wv.Renderer(vol, WHITE, device=device, interpolation=interpolation)
    for skip in wv.SKIPS:
        img = r.render(cam, width=48, height=48, blending="isosurface", isovalue=0.0, depth=True, skip=skip)
        hit, t, _, d = analytic_hits(cam, 48, 48, centre, R)
        # Pixels whose ray comes within a voxel of the rim are ambiguous; judge the others.
        o, _ = cam.rays(48, 48)
        miss_dist = np.linalg.norm(np.cross(centre - o, d), axis=-1)
        clear = np.abs(miss_dist - R) > 1.0
        assert np.array_equal(img[..., 3][clear] > 0, hit[clear]), skip
        inner = hit & (miss_dist < R - 1.0)
        assert inner.sum() > 200
        # Depth along the ray vs the true radius: the distance-field value at the hit is ~0.
        p = o + d * r.depth[..., None].astype(np.float64)
        radial = np.linalg.norm(p[inner] - centre, axis=-1)
        assert np.abs(radial - R).max() <= 0.05, (skip, np.abs(radial - R).max())


def test_shaded_normals_match_the_analytic_normal(device):
    vol, centre = sphere(spacing=(1.0, 0.8, 1.25))
    cam = wv.Camera.orbit(vol, azimuth=-30, elevation=25, zoom=1.5)
    # Diffuse only under a headlight: intensity = |N · V|, so the shading angle is recoverable.
    img = wv.render(vol, WHITE, cam, width=48, height=48, device=device, interpolation="exact",
                    blending="isosurface", isovalue=0.0, shade=True, ambient=0.0, diffuse=1.0, specular=0.0)
    hit, _, normal, d = analytic_hits(cam, 48, 48, centre, R)
    cos_true = np.abs(np.sum(normal * d, axis=-1))
    away_from_rim = hit & (cos_true > 0.5)
    assert away_from_rim.sum() > 200
    got = np.degrees(np.arccos(np.clip(img[..., 0][away_from_rim], 0, 1)))
    want = np.degrees(np.arccos(cos_true[away_from_rim]))
    assert np.abs(got - want).max() <= 2.0


def test_shaded_composite_is_lit_and_matches_reference(device):
    from warpvol.reference import render_reference

    vol, _ = sphere()
    # Opacity kinks on table entries: the kernels' table then equals the exact control points.
    tf = on_lut_grid(wv.TransferFunction([(-50, (1, 0.8, 0.6)), (50, (1, 0.8, 0.6))],
                                         [(-50, 0), (0, 0), (3, 0.6), (50, 0.6)]))
    cam = wv.Camera.orbit(vol, azimuth=10, zoom=1.4)
    kw = dict(width=24, height=24, shade=True, specular=0.5)
    got = wv.render(vol, tf, cam, device=device, interpolation="exact", **kw)
    ref = render_reference(vol, tf, cam, **kw)
    flat = wv.render(vol, tf, cam, device=device, interpolation="exact", width=24, height=24)
    assert np.abs(got - ref).max() <= 1e-4
    assert np.abs(got - flat).max() > 0.05, "shading must change the image"


@pytest.mark.parametrize("blending", [b for b, m in wv.march.BLEND_MODES.items() if m.lit])
def test_zero_gradient_shading_is_finite(device, blending):
    mode = wv.march.BLEND_MODES[blending]
    for data in (np.zeros((8, 8, 8), np.float32), np.full((8, 9, 10), 7.0, np.float32)):
        vol = wv.Volume(data)
        tf = wv.TransferFunction([(0, (1, 1, 1)), (10, (1, 1, 1))], [(0, 0.5), (10, 0.5)])
        img = wv.render(vol, tf, width=16, height=16, device=device, shade=True, blending=blending,
                        isovalue=3.0 if mode.needs_isovalue else None,
                        gradient_opacity=(0.0, 1.0) if mode.gradient_opacity else None)
        assert np.isfinite(img).all() and img.min() >= 0 and img.max() <= 1


def test_gradient_opacity_hides_flat_regions(device):
    vol, _ = sphere()
    tf = wv.TransferFunction([(-50, (1, 1, 1)), (50, (1, 1, 1))], [(-50, 0.3), (50, 0.3)])
    cam = wv.Camera.orbit(vol)
    plain = wv.render(vol, tf, cam, width=24, height=24, device=device, interpolation="exact")
    # |grad| of a distance field is 1 per mm: a ramp above that removes everything.
    gone = wv.render(vol, tf, cam, width=24, height=24, device=device, interpolation="exact",
                     gradient_opacity=(2.0, 3.0))
    assert plain[..., 3].max() > 0.5 and gone[..., 3].max() == 0


def test_unshaded_kernel_contains_no_gradient_code():
    import warp as wp

    plain = RenderConfig(blending="composite", shade=False)
    lit = RenderConfig(blending="composite", shade=True)
    assert "gradients" in plain.left_out() and "gradients" not in lit.left_out()
    mip = RenderConfig(blending="maximum", shade=True)
    assert not mip.shade and "compositing" in mip.left_out(), "MIP drops shading and compositing"
    # The generated C++ of the unshaded kernel calls no gradient or lighting function.
    sources = {}
    for cfg in (plain, lit):
        k = get_kernel(cfg)
        builder = wp._src.context.ModuleBuilder(k.module, k.module.options)
        sources[cfg] = builder.codegen("cpu")
    assert "index_to_world_gradient" not in sources[plain] and "blinn_phong" not in sources[plain]
    assert "index_to_world_gradient" in sources[lit] and "blinn_phong" in sources[lit]
    tex = get_kernel(RenderConfig(interpolation="texture"))
    src = wp._src.context.ModuleBuilder(tex.module, tex.module.options).codegen("cpu")
    assert "trilinear" not in src and "texture_sample" in src


def test_second_frame_builds_nothing(device):
    vol, _ = sphere()
    r = wv.Renderer(vol, WHITE, device=device)
    cfgs = [r.config(blending="composite", shade=True), r.config(blending="isosurface", isovalue=0.0)]
    r.prepare(*cfgs)
    before = set(built_configs())
    kernels = [get_kernel(c) for c in cfgs]
    r.render(width=8, height=8, shade=True)
    r.render(width=8, height=8, blending="isosurface", isovalue=0.0)
    r.render(width=8, height=8, shade=True)
    assert set(built_configs()) == before
    assert [get_kernel(c) for c in cfgs] == kernels
    variants = r.kernel_variants()
    assert any("lighting" not in left for left in variants.values())
