"""VTK image files (``.vti`` XML ImageData, legacy ``.vtk``) through VTK's readers, with errors raised.

VTK readers report damage through error and warning events (by default only printed to the log)
and may still return a grid with missing arrays. Here every such event becomes a ``ValueError``
naming the file, and the grid read is checked (one value per point) before it becomes a Volume.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from warpvol.volume import Volume


def read_vtk(path: Path) -> Volume:
    """Read a ``.vti``/``.vtk`` image into a Volume (VTK's world geometry, direction included)."""
    import pyvista as pv  # noqa: PLC0415  (heavy import, only when needed)

    if path.suffix.lower() == ".vti":
        check_vti_extents(path)
    try:
        reader = pv.get_reader(str(path))
    except ValueError as exc:
        raise ValueError(f"{path}: VTK has no reader for this file: {exc}") from exc
    grid = run_reader(reader.reader, path, reader.read)
    grid = as_image_data(pv.wrap(grid) if not isinstance(grid, pv.DataSet) else grid, path)
    return volume_from_grid(grid, path)


def check_vti_extents(path: Path) -> None:
    """The pieces of a ``.vti`` file cover its WholeExtent (VTK leaves uncovered points uninitialised)."""
    with open(path, "rb") as fh:
        blob = fh.read()
    cut = blob.find(b"<AppendedData")
    head = blob if cut < 0 else blob[:cut]  # raw appended bytes could match the patterns by chance
    whole = re.search(rb"<ImageData\b[^>]*\bWholeExtent=\"([^\"]*)\"", head)
    pieces = re.findall(rb"<Piece\b[^>]*\bExtent=\"([^\"]*)\"", head)
    if whole is None or not pieces:
        return  # not the XML layout checked here; VTK's own errors still apply
    try:
        w = np.array(whole.group(1).split(), dtype=np.int64).reshape(3, 2)
        p = np.array([e.split() for e in pieces], dtype=np.int64).reshape(len(pieces), 3, 2)
    except ValueError:
        raise ValueError(f"{path}: WholeExtent {whole.group(1)!r} or a Piece Extent is not 6 integers; "
                         "the file is damaged, re-export it") from None
    inside = np.all(p[:, :, 0] >= w[:, 0]) and np.all(p[:, :, 1] <= w[:, 1]) and np.all(p[:, :, 1] >= p[:, :, 0])
    covered = np.array_equal(p[:, :, 0].min(axis=0), w[:, 0]) and np.array_equal(p[:, :, 1].max(axis=0), w[:, 1])
    if not (inside and covered):
        raise ValueError(
            f"{path}: the Piece Extent(s) {[e.decode() for e in pieces]} do not cover WholeExtent "
            f"{whole.group(1).decode()!r}; the file is damaged (VTK would leave points uninitialised), re-export it"
        )


def run_reader(vtk_reader, path: Path, read=None):
    """Run a VTK reader, turning its error and warning events into one ``ValueError``.

    Args:
        vtk_reader: The VTK algorithm (e.g. ``vtkMetaImageReader``) whose file name is set.
        path: The file, for the message.
        read: What to call to read (default ``vtk_reader.Update`` then ``GetOutput``).

    Returns:
        What ``read`` returns.
    """
    messages: list[str] = []

    from vtkmodules.util.misc import calldata_type  # noqa: PLC0415
    from vtkmodules.util.vtkConstants import VTK_STRING  # noqa: PLC0415

    # An observer also keeps VTK from printing the message itself; the text reaches it as call data.
    @calldata_type(VTK_STRING)
    def record_text(obj, event, text=None):
        messages.append(str(text).strip().splitlines()[-1] if text else f"{event} in {obj.GetClassName()}")

    tags = []
    targets = [vtk_reader, vtk_reader.GetExecutive()]
    for target in targets:
        for event in ("ErrorEvent", "WarningEvent"):
            tags.append((target, target.AddObserver(event, record_text)))
    # Helpers inside a reader (e.g. the vtkDataReader of legacy .vtk files) report through the
    # global output window instead; pyvista's catcher records those.
    from pyvista.core.utilities.observers import VtkErrorCatcher  # noqa: PLC0415

    try:
        with VtkErrorCatcher(raise_errors=False, send_to_logging=False) as catcher:
            try:
                out = read() if read is not None else (vtk_reader.Update(), vtk_reader.GetOutput())[1]
            except Exception as exc:  # pyvista raises its own VTKExecutionError for some failures
                messages.append(str(exc).strip().splitlines()[-1])
                out = None
    finally:
        for target, tag in tags:
            target.RemoveObserver(tag)
    messages += [str(getattr(e, "alert", e)).strip().splitlines()[-1] for e in catcher.events]
    if messages or out is None:
        detail = "; ".join(dict.fromkeys(messages)) or "the reader returned nothing"
        raise ValueError(f"cannot read {path}: VTK reports {detail}. The file is truncated or damaged; "
                         "re-export it from the source data")
    return out


def volume_from_grid(grid, path: Path) -> Volume:
    """Volume from a pyvista ImageData, checking it holds one scalar value per point (or cell)."""
    names = list(grid.point_data.keys()) + list(grid.cell_data.keys())
    if not names:
        raise ValueError(f"{path} holds no data arrays (truncated, or only geometry?)")
    name = grid.active_scalars_name or names[0]
    values = grid.point_data[name] if name in grid.point_data else grid.cell_data[name]
    expected = grid.n_points if name in grid.point_data else grid.n_cells
    if len(values) != expected:
        raise ValueError(
            f"{path}: array {name!r} holds {len(values)} values for {expected} "
            f"{'points' if name in grid.point_data else 'cells'} of a {grid.dimensions} grid; "
            "the file is truncated or its dimensions are wrong"
        )
    return Volume.from_pyvista(grid, scalars=name)


def as_image_data(grid, path: Path):
    """Return ``grid`` as a ``pyvista.ImageData``; a uniform RectilinearGrid is converted."""
    import pyvista as pv  # noqa: PLC0415

    if isinstance(grid, pv.ImageData):
        return grid
    if isinstance(grid, pv.RectilinearGrid):
        coords = [np.asarray(c, dtype=np.float64) for c in (grid.x, grid.y, grid.z)]
        steps = []
        for axis, c in zip("xyz", coords, strict=True):
            d = np.diff(c) if c.size > 1 else np.array([1.0])
            if not np.allclose(d, d[0], rtol=1e-4, atol=0) or d[0] == 0:
                raise ValueError(f"{path}: RectilinearGrid {axis} coordinates are not evenly spaced; got steps {d[:5]}")
            steps.append(d[0])
        image = pv.ImageData(
            dimensions=grid.dimensions,
            spacing=tuple(abs(s) for s in steps),
            origin=tuple(c[0] for c in coords),
        )
        image.direction_matrix = np.diag(np.sign(steps))
        for name in grid.point_data:
            image.point_data[name] = grid.point_data[name]
        for name in grid.cell_data:
            image.cell_data[name] = grid.cell_data[name]
        if grid.active_scalars_name:
            image.set_active_scalars(grid.active_scalars_name)
        return image
    raise ValueError(f"{path} holds a {type(grid).__name__}, not a regular image grid (ImageData)")


