"""The label-map options of ``warpvol render`` and ``warpvol view`` (docs/labels.md):
``--labels PATH``, ``--as-labels``, ``--label-colors PATH`` (``--label-colors-format``), and the
note that offers the label mode for segmentation-like input."""

from __future__ import annotations

import sys

__all__ = ["add_label_arguments", "label_scene"]


def add_label_arguments(parser) -> None:
    parser.add_argument("--labels", metavar="PATH", default=None,
                        help="a label volume on the input's grid (NIfTI, NRRD, ...), drawn over it, one colour per "
                             "label")
    parser.add_argument("--as-labels", action="store_true",
                        help="draw the input itself as a label map (an integer segmentation)")
    parser.add_argument("--label-colors", metavar="PATH", default=None,
                        help="label colours: a 3D Slicer .ctbl/.txt, ITK-SNAP label description or FreeSurfer LUT file")
    parser.add_argument("--label-colors-format", choices=("auto", "slicer", "itksnap", "freesurfer"), default="auto",
                        help="the --label-colors file's format when its header and name do not say (default: auto)")


def label_scene(volume, args):
    """(what to draw, keyword arguments for Renderer / Viewer) from the label options; offers the
    label mode (a note on stderr) for an integer input with few values drawn without them."""
    from ..scene.labels import LabelMap, looks_like_labels, read_label_colors  # noqa: PLC0415

    colors = read_label_colors(args.label_colors, args.label_colors_format) if args.label_colors else None
    if args.as_labels and args.labels:
        raise ValueError("give --as-labels (the input is the label map) or --labels PATH, not both")
    if args.as_labels:
        return LabelMap(volume, colors), {}
    if args.labels:
        from ..io import load  # noqa: PLC0415

        return volume, {"labels": LabelMap(load(args.labels, progress=False), colors)}
    if colors is not None:
        raise ValueError("--label-colors colours a label map: add --labels PATH or --as-labels")
    if args.preset is None and looks_like_labels(volume):
        print("warpvol: note: the input holds few integer values and looks like a label map; --as-labels draws "
              "one colour per label", file=sys.stderr)
    return volume, {}
