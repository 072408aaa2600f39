"""Label colour tables read from files: 3D Slicer, ITK-SNAP and FreeSurfer (docs/labels.md).

Each format is read by its own definition, and a file whose format cannot be told is refused
rather than guessed: Slicer's and FreeSurfer's lines look alike (``index name r g b a``) but their
4th colour column means opposite things (Slicer: an opacity, 255 = opaque; FreeSurfer: a
transparency, 0 = opaque, ``alpha = 255 - t`` in FreeSurfer's ``CTABreadASCII``), so reading one
as the other turns every label invisible or every label (background included) opaque.

The background label (0) is transparent by default whatever the file gives it, as Slicer,
ITK-SNAP and FreeSurfer's viewers draw it (FreeSurfer's own table says ``0 Unknown 0 0 0 0``,
which its reading makes opaque black).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

from ..conventions import MAX_LABEL  # labels are stored as uint16 on the device

__all__ = ["FORMATS", "MAX_LABEL", "LabelColors", "read_label_colors"]

#: What ``read_label_colors(format=)`` takes.
FORMATS = ("auto", "slicer", "itksnap", "freesurfer")

_ITKSNAP = re.compile(r'^\s*(\d+)\s+(\d+)\s+(\d+)\s+(\d+)\s+(\S+)\s+(\d+)\s+(\d+)\s+"(.*)"\s*$')
_WHOLE = re.compile(r"^[+-]?\d+$")


@dataclass(frozen=True)
class LabelColors:
    """A colour table read from a file (or made in code): label → (r, g, b, a) in 0..1, and names.

    Attributes:
        colors: ``{label: (r, g, b, a)}``, components in 0..1 (``a`` is the label's opacity).
        names: ``{label: name}`` where the file names them.
        source: What it was read from (a path, or ``"default"``).
        format: The format it was read as (``"slicer"``, ``"itksnap"``, ``"freesurfer"``).
    """

    colors: dict
    names: dict
    source: str = ""
    format: str = ""

    def __len__(self) -> int:
        return len(self.colors)


def _tell_format(path: Path, header: list[str], entries: list) -> str | None:
    """The format the file says it is (its header, else its name), or None when it does not say."""
    if entries and all(_ITKSNAP.match(ln) for _, ln in entries):
        return "itksnap"  # quoted names: no other format has them
    squeezed = [h.lower().replace(" ", "").replace("\t", "") for h in header]
    if any(h.startswith("#itk-snaplabeldescriptionfile") for h in squeezed):
        return "itksnap"  # its header, with a line that is not its shape: that line is named
    slicer = any(h.startswith("#colortablefile") for h in squeezed)  # Slicer's writer's first line (and path)
    freesurfer = any(("freesurfercolorlut" in h or h.startswith("#no.labelname"))
                     and not h.startswith("#colortablefile") for h in squeezed)
    if slicer != freesurfer:
        return "slicer" if slicer else "freesurfer"
    if slicer:
        return None  # both headers: it says two things
    name = path.name.lower()
    if path.suffix.lower() == ".ctbl":
        return "slicer"  # Slicer's own extension
    if "freesurfercolorlut" in name or path.suffix.lower() == ".ctab":  # FreeSurfer's LUT and ctab files
        return "freesurfer"
    return None


def _refuse_unknown(path: Path, entries: list):
    i, ln = next(((i, ln) for i, ln in entries if len(ln.split()) >= 6), entries[0])
    a = ln.split()[-1]
    raise ValueError(
        f"{path}:{i}: cannot tell whether this colour table is 3D Slicer's or FreeSurfer's ({ln!r}): the last "
        f"column ({a}) is an opacity in Slicer's (255 = opaque) and a transparency in FreeSurfer's (0 = opaque), "
        "and the file has neither Slicer's '# Color table file' header (or .ctbl name) nor FreeSurfer's "
        "'$Id: FreeSurferColorLUT' / '#No. Label Name:' header (or ColorLUT / .ctab name). Say which: "
        "read_label_colors(path, format='freesurfer') or format='slicer' (warpvol: --label-colors-format)")


def _whole(path, i, ln, what, token, hi=255) -> int:
    """``token`` as a whole number in 0..hi, or an error naming the file, the line and the value."""
    if not _WHOLE.match(token) or not 0 <= int(token) <= hi:
        raise ValueError(f"{path}:{i}: {what} must be a whole number in 0..{hi}, got {token!r} in {ln!r}")
    return int(token)


def _line(path, i, ln, fmt):
    """(label, (r, g, b) 0..255, alpha 0..1, name) of one entry, by ``fmt``'s own definition."""
    if fmt == "itksnap":
        m = _ITKSNAP.match(ln)
        if m is None:
            raise ValueError(f"{path}:{i}: not an ITK-SNAP label line (IDX R G B A VIS MSH \"LABEL\"): {ln!r}")
        label = _whole(path, i, ln, "the label", m.group(1), MAX_LABEL)
        rgb = tuple(_whole(path, i, ln, "a colour component", m.group(k)) for k in (2, 3, 4))
        try:
            alpha = float(m.group(5))
        except ValueError:
            alpha = math.nan
        if not 0.0 <= alpha <= 1.0:  # NaN and inf fail too
            raise ValueError(f"{path}:{i}: the opacity A must be a number in 0..1, got {m.group(5)!r} in {ln!r}")
        visible = _whole(path, i, ln, "VIS", m.group(6), 1)
        return label, rgb, alpha if visible else 0.0, m.group(8)
    parts = ln.split()
    # FreeSurfer: "%d %s %d %d %d %d [%d]" (one-word name, an optional tissue type); Slicer: a one-word
    # name by its definition (spaces written as underscores), more words taken as the name here.
    if fmt == "freesurfer" and len(parts) in (6, 7):
        head, name, nums = parts[0], parts[1], parts[2:6]
        if len(parts) == 7:
            _whole(path, i, ln, "the tissue type", parts[6].lstrip("-"), 1 << 30)
    elif fmt == "slicer" and len(parts) >= 6:
        head, name, nums = parts[0], " ".join(parts[1:-4]), parts[-4:]
    else:
        shape = "index name r g b t [tissue type]" if fmt == "freesurfer" else "index name r g b a"
        raise ValueError(f"{path}:{i}: not a {fmt} colour line ({shape}): {ln!r}")
    label = _whole(path, i, ln, "the label", head, MAX_LABEL)
    last = "the transparency" if fmt == "freesurfer" else "the opacity"
    r, g, b, a = (_whole(path, i, ln, what, t) for what, t in zip(("red", "green", "blue", last), nums, strict=True))
    return label, (r, g, b), ((255 - a) if fmt == "freesurfer" else a) / 255.0, name


def read_label_colors(path, format: str = "auto", *, background: int | None = 0) -> LabelColors:  # noqa: A002
    """Read a label colour table, each format by its own definition.

    Args:
        path: The file.
        format: ``"slicer"`` (3D Slicer's ``.ctbl`` / ``.txt``: ``index name r g b a``, 0..255,
            ``a`` an opacity), ``"itksnap"`` (ITK-SNAP's label description file:
            ``IDX R G B A VIS MSH "LABEL"``, A in 0..1, VIS 0 hides the label), ``"freesurfer"``
            (``index name r g b t [tissue type]``, 0..255, ``t`` a transparency: opacity is
            ``1 - t / 255``), or ``"auto"``: ITK-SNAP when the lines end in a quoted name, else what
            the file's header says (ITK-SNAP's ``# ITK-SnAP Label Description File``; Slicer's
            ``# Color table file``; FreeSurfer's
            ``$Id: FreeSurferColorLUT`` or ``#No. Label Name:``), else its name (``.ctbl``: Slicer;
            ``*ColorLUT*`` or ``.ctab``: FreeSurfer). A file that says none of these is refused.
        background: The label drawn transparent whatever the file gives it (0, as Slicer,
            ITK-SNAP and FreeSurfer display it), or ``None`` to keep the file's opacity for it.

    Returns:
        A :class:`LabelColors` for :class:`~warpvol.LabelMap`'s ``colors``.

    Raises:
        ValueError: A file whose format cannot be told (``format=`` is the fix), a line that is not
            of its format, a value that is not a whole number in range (inf, NaN, 1.5, 300; the
            file, line and value are named), or no entries at all.
    """
    if format not in FORMATS:
        raise ValueError(f"unknown label colour format {format!r}; valid formats are {', '.join(FORMATS)}")
    path = Path(path)
    text = path.read_text(encoding="utf-8", errors="replace")
    lines = [(i + 1, ln.strip()) for i, ln in enumerate(text.splitlines())]
    entries = [(i, ln) for i, ln in lines if ln and not ln.startswith("#")]
    if not entries:
        raise ValueError(f"{path} holds no label colours")
    if format == "auto":
        first = entries[0][0]
        format = _tell_format(path, [ln for i, ln in lines if i < first and ln.startswith("#")], entries)  # noqa: A001
        if format is None:
            _refuse_unknown(path, entries)
    colors, names = {}, {}
    for i, ln in entries:
        label, (r, g, b), alpha, name = _line(path, i, ln, format)
        colors[label] = (r / 255.0, g / 255.0, b / 255.0, alpha)
        if name:
            names[label] = name
    if background is not None and background in colors:
        colors[background] = colors[background][:3] + (0.0,)
    return LabelColors(colors, names, str(path), format)
