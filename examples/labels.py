"""A label map over a CT (one ray), and the labels alone with one switched off, side by side.

    python examples/labels.py                       # the bundled CT phantom, labels made by thresholds
    python examples/labels.py ct.nii.gz --labels seg.nii.gz --colors GenericAnatomyColors.ctbl

Without --labels the segmentation is made here: 1 = bone (HU >= 300), 2 = soft tissue (-200..300 HU),
3 = a ball in the middle. The right tile hides label 2, so only bone and the ball remain.
"""

import argparse

import numpy as np

import warpvol as wv


def threshold_labels(ct: wv.Volume) -> np.ndarray:
    hu = ct.data.astype(np.float32)
    labels = np.zeros(ct.shape, np.uint8)
    labels[(hu >= -200) & (hu < 300)] = 2
    labels[hu >= 300] = 1
    z, y, x = np.indices(ct.shape)
    c = np.array(ct.shape) / 2
    r = (((z - c[0]) * ct.spacing[2]) ** 2 + ((y - c[1]) * ct.spacing[1]) ** 2 + ((x - c[2]) * ct.spacing[0]) ** 2)
    labels[r < (0.12 * ct.length) ** 2] = 3
    return labels


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("input", nargs="?", default=None, help="the scalar volume (the bundled CT when omitted)")
    p.add_argument("--labels", default=None, help="a label volume on the same grid (NIfTI, NRRD, ...)")
    p.add_argument("--colors", default=None, help="a Slicer .ctbl/.txt, ITK-SNAP or FreeSurfer colour table")
    p.add_argument("--hide", type=int, nargs="*", default=[2], help="labels to switch off in the right tile")
    p.add_argument("--size", type=int, nargs=2, default=(384, 384), metavar=("W", "H"))
    p.add_argument("--device", default=None)
    p.add_argument("--output", default="labels.png")
    p.add_argument("--headless", action="store_true", help="only write the PNG, show no window")
    args = p.parse_args()

    ct = wv.load(args.input or wv.sample_path(), progress=False)
    seg = wv.load(args.labels, progress=False) if args.labels else threshold_labels(ct)
    colors = wv.read_label_colors(args.colors) if args.colors else {1: (0.95, 0.9, 0.75, 0.6),
                                                                  2: (0.85, 0.3, 0.25, 0.06),
                                                                  3: (0.2, 0.6, 1.0, 0.5)}
    labels = wv.LabelMap(seg if isinstance(seg, wv.Volume) else wv.Volume(seg, spacing=ct.spacing, origin=ct.origin,
                                                                          direction=ct.direction), colors)
    clear_soft = wv.TransferFunction.preset("ct-bone")
    cam = wv.Camera.orbit(ct, azimuth=30, elevation=15)
    w, h = args.size
    r = wv.Renderer(ct, clear_soft, labels=labels, device=args.device, shade=True)
    overlay = r.render(cam, width=w, height=h, pixel="uint8")
    r.set_labels(labels.hide(*args.hide))  # a table upload: the same kernel draws the next frame
    hidden = r.render(cam, width=w, height=h, pixel="uint8")
    path = wv.save_png(args.output, np.concatenate([overlay, hidden], axis=1))
    print(f"wrote {path.resolve()}")
    if not args.headless:
        wv.show(np.concatenate([overlay, hidden], axis=1))


if __name__ == "__main__":
    main()
