"""Meshes inside a CT: a spherical "target" and a straight access path inside the semi-transparent
head, and the skull as an isosurface mesh.

    python examples/mesh.py [FOLDER] --device cuda:0

Writes one PNG of three tiles: the volume alone; the volume with the target and path meshes in it
(rays stop at a mesh, the tissue and bone in front of it are composited over its shaded colour);
the skull extracted as a mesh (Mesh.isosurface) with the path entering it.
"""

import argparse

import numpy as np
import pyvista as pv

import warpvol as wv


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("input", nargs="?", default=None, help="DICOM folder or volume file (default: bundled sample)")
    p.add_argument("--bone", type=float, default=300.0, help="isovalue of the skull mesh, HU (default 300)")
    p.add_argument("--size", type=int, nargs=2, default=(384, 384), metavar=("W", "H"), help="size of each tile")
    p.add_argument("--device", default=None)
    p.add_argument("--output", default="mesh.png")
    p.add_argument("--headless", action="store_true", help="only write the PNG, show no window")
    args = p.parse_args()

    volume = wv.load(args.input or wv.sample_path())
    # Soft tissue faint, bone a little stronger: the meshes show through both.
    tf = wv.TransferFunction([(-1024, (0.0, 0.0, 0.0)), (-200, (0.75, 0.5, 0.4)), (200, (0.9, 0.7, 0.6)),
                              (700, (1.0, 1.0, 0.9))],
                             [(-1024, 0.0), (-300, 0.0), (-100, 0.01), (200, 0.01), (400, 0.08), (772, 0.1)],
                             name="faint-head")
    centre = np.asarray(volume.center)
    target_at = centre + np.array([15.0, -20.0, 10.0])
    target = wv.Mesh.from_pyvista(pv.Sphere(radius=12, center=target_at), color=(0.9, 0.15, 0.1), specular=0.5)
    entry = target_at + np.array([0.0, -80.0, 30.0])  # in front of the face
    path = wv.Mesh.from_pyvista(pv.Cylinder(center=(entry + target_at) / 2, direction=entry - target_at, radius=2.5,
                                            height=float(np.linalg.norm(entry - target_at))), color=(0.2, 0.7, 1.0))
    skull = wv.Mesh.isosurface(volume, args.bone, color=(0.95, 0.92, 0.8))
    print(f"skull mesh: {skull.n_faces} triangles")
    renderer = wv.Renderer(volume, tf, device=args.device, width=args.size[0], height=args.size[1])
    camera = wv.Camera.orbit(volume, azimuth=30, elevation=15, zoom=1.6)
    tiles = [renderer.render(camera), renderer.render(camera, meshes=[target, path]),
             renderer.render(camera, meshes=[skull, path])]
    image = np.concatenate(tiles, axis=1)
    out = wv.save_png(args.output, image)
    print(f"wrote {out.resolve()}")
    if not args.headless:
        wv.show(image)


if __name__ == "__main__":
    main()
