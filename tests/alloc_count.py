"""The allocation counter of the backward-memory tests (test_drr.py, test_dvr_grad.py)."""

from __future__ import annotations

import warp as wp


def count_allocations(monkeypatch) -> list[int]:
    """A list that collects, from now until ``monkeypatch`` undoes it, the capacity in bytes of
    every ``wp.array`` made by any route (empty, zeros, from NumPy, ...), views and wrappers of
    existing memory (``ptr=``) left out: they allocate nothing. Clear it before what you count."""
    sizes: list[int] = []
    real_init = wp.array.__init__

    def counting_init(self, *args, **kwargs):
        real_init(self, *args, **kwargs)
        if kwargs.get("ptr") is None:
            sizes.append(self.capacity)

    monkeypatch.setattr(wp.array, "__init__", counting_init)
    return sizes
