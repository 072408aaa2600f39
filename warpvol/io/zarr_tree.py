"""What in a folder belongs to its Zarr store: ``save_ome_zarr(overwrite=True)`` and ``warpvol
convert --overwrite`` remove a store only when every file in it is the store's own (issue #29
item 12: a user's notes or segmentation kept inside ``scan.ome.zarr`` were deleted with it).

A store is a tree of nodes: a group or array is a folder with its metadata (``zarr.json`` in
zarr v3; ``.zgroup`` / ``.zarray`` with ``.zattrs`` and consolidated ``.zmetadata`` in v2). A
group's sub-folders are nodes; an array's other entries are its chunks (or shards), named by
the chunk key encodings of either version: ``c/0/1/2``, ``c.0.1.2``, ``0.1.2`` or ``0/1/2``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

__all__ = ["foreign_entries"]

_V3 = ("zarr.json",)
_V2 = (".zgroup", ".zarray", ".zattrs", ".zmetadata")
_CHUNK = re.compile(r"(c|c[./]?\d+(\.\d+)*|\d+(\.\d+)*)")  # one path component of a chunk key
_DIGITS = re.compile(r"\d+(\.\d+)*")


def foreign_entries(root, limit: int = 5) -> list[Path] | None:
    """Up to ``limit`` files or folders under ``root`` that are not part of its Zarr store, or
    None when ``root`` is not a store at all (no readable group or array metadata at its top)."""
    root = Path(root)
    found: list[Path] = []
    if _node(root, found, limit) is None:
        return None
    return found


def _node(d: Path, found: list[Path], limit: int):
    """Walk node ``d``; its kind ("group" / "array"), or None when ``d`` is not a node."""
    if (d / "zarr.json").is_file():
        try:
            kind = json.loads((d / "zarr.json").read_text()).get("node_type")
        except (OSError, ValueError, AttributeError):
            return None
        own = _V3
    elif (d / ".zarray").is_file() or (d / ".zgroup").is_file():
        kind, own = ("array" if (d / ".zarray").is_file() else "group"), _V2
    else:
        return None
    if kind not in ("group", "array"):
        return None
    for child in sorted(d.iterdir()):
        if len(found) >= limit:
            break
        if child.is_symlink():  # never the store's own: a link to the user's data
            found.append(child)
        elif child.name in own and child.is_file():
            continue
        elif kind == "group":
            if not (child.is_dir() and _node(child, found, limit) is not None):
                found.append(child)
        elif not (_CHUNK.fullmatch(child.name) and _chunk_tree(child, found, limit)):
            found.append(child)
    return kind


def _chunk_tree(p: Path, found: list[Path], limit: int) -> bool:
    """True when ``p`` (a chunk file, or a folder of the key's further components) is all chunks;
    foreign entries deeper in it are added to ``found``."""
    if p.is_file():
        return True
    if not p.is_dir():
        return False
    for child in sorted(p.iterdir()):
        if len(found) >= limit:
            break
        if child.is_symlink() or not (_DIGITS.fullmatch(child.name) and _chunk_tree(child, found, limit)):
            found.append(child)
    return True
