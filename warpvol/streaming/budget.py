"""How much a streamed frame needs: the default pool budget, and what a frame short of its budget
says (:meth:`~warpvol.streaming.source.BrickStream.shortfall`)."""

from __future__ import annotations

import numpy as np


class StreamBudgetError(RuntimeError):
    """A streamed frame that cannot be drawn at the wanted level of detail within its memory budget
    (``render(..., strict=True)``); the message gives the budget that would hold it."""


def _mib(n: int) -> str:
    return f"{n / (1 << 20):.3g} MiB"


#: What :func:`default_budget` gives, in words (the command line's help says it from here).
DEFAULT_BUDGET = "half the GPU's free memory (a quarter of the available memory on the CPU), at most 4 GiB"


def default_budget(device) -> int:
    """Pool bytes when none is given: half the device's free memory (CUDA) or a quarter of the
    available memory (CPU), at most 4 GiB (:data:`DEFAULT_BUDGET`)."""
    if device.is_cuda:
        free = int(getattr(device, "free_memory", 0) or device.total_memory)
        return min(free // 2, 4 << 30)
    from ..limits import _available_memory  # noqa: PLC0415

    return min((_available_memory() or 4 << 30) // 4, 4 << 30)


def shortfall_text(r, coarse: int) -> str:
    """The message for renderer ``r``'s converged frame with ``coarse`` pixels drawn coarser than
    wanted because its pool is short: the bricks it holds, those the view wants, the budget to try."""
    source = r.multiscale.metadata.get("source") or "the volume"
    pinned = int(r.pool.pinned.sum())
    used = int(np.count_nonzero((r.pool.last_used == r._frame_no) & ~r.pool.pinned))
    # Counted at bias 0 where it was seen, else the bricks in use times 8 a level of bias (an
    # estimate: empty children are not read), never more than the finer levels hold.
    finer = r.table.size - r.multiscale.levels[-1].nbricks
    wanted = min(max(r._wanted, used * 8 ** r.bias, r.pool.nslots - pinned + 1), finer)
    need = (wanted + pinned + 8) * r.pool.slot_bytes
    need_text = f"{-(-need // (1 << 20))} MiB" if need > 1 << 20 else f"{-(-need // 1024)} KiB"
    return (f"{source}: the frame is not at full detail: {coarse} pixels are drawn from coarser "
            f"levels than wanted, because memory_budget {_mib(r.memory_budget)} holds {r.pool.nslots} "
            f"bricks ({pinned} of them the coarsest level) and the view wants about {wanted} others at the "
            f"level of detail it asks for: try memory_budget=\"{need_text}\" to draw it in full (or a larger "
            "lod_factor: coarser levels wanted)")
