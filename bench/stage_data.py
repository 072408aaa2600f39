"""Copy the scenes the GPU run needs into one compact, git-ignored folder that can travel with it.

    python -m bench.stage_data                       # ../shared/data → .bench-data
    python -m bench.stage_data --src DIR --dst DIR

The DICOM series become single compressed ``.npz`` files (:func:`bench.scenes.make_cache`: the
volume in its stored dtype, int16 HU for the phantom, with spacing / origin / direction); the
embryo ``.npz`` and the engine ``.raw.gz`` are copied as they are. ``git.json`` records the commit
and dirty flag of the tree at staging time, for machines where the copy has no ``.git``
(:func:`bench.common.environment` falls back to it). Prints the folder's size at the end: the
device takes at most 64 MiB of working tree plus carried folders per call.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from . import scenes

#: Files copied unchanged from ``<src>/volumes``.
COPIED = ("embryo_256x256x256_uint8.npz", "engine_256x256x128_uint8.raw.gz")


def stage(src: Path, dst: Path, log=print) -> int:
    """Write every scene file into ``dst``; returns the total size in bytes."""
    dst.mkdir(parents=True, exist_ok=True)
    for name, rel in (("phantom512", "dicom/ct_head_phantom_512px"), ("body512", "dicom/ct_body_jpeg2000")):
        out = dst / f"{name}.npz"
        if out.exists():
            log(f"{out} exists, kept")
        elif (src / rel).exists():
            scenes.make_cache(src / rel, out)
            log(f"{out}: {out.stat().st_size / 2**20:.1f} MiB")
        else:
            log(f"!! {src / rel} missing: {name} not staged")
    for fname in COPIED:
        s = src / "volumes" / fname
        if s.exists():
            shutil.copy2(s, dst / fname)
            log(f"{dst / fname}: {s.stat().st_size / 2**20:.1f} MiB")
        else:
            log(f"!! {s} missing")
    from .common import _git  # noqa: PLC0415

    (dst / "git.json").write_text(json.dumps(_git()))
    total = sum(p.stat().st_size for p in dst.iterdir() if p.is_file())
    log(f"{dst}: {total / 2**20:.1f} MiB in all")
    return total


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--src", default=str(scenes.SHARED_DATA))
    p.add_argument("--dst", default=str(scenes.DEFAULT_DATA))
    args = p.parse_args(argv)
    stage(Path(args.src), Path(args.dst))
    return 0


if __name__ == "__main__":
    sys.exit(main())
