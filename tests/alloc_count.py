"""The allocation counter of the backward-memory tests (test_drr.py, test_dvr_grad.py), and the
guard of the tests that a size is refused before anything is allocated."""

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


def forbid_allocation(monkeypatch) -> None:
    """From now until ``monkeypatch`` undoes it, ``wp.empty`` and ``wp.zeros`` fail the test: what
    follows must be refused before it allocates."""

    def no_alloc(*a, **k):
        raise AssertionError("allocated before refusing")

    monkeypatch.setattr(wp, "empty", no_alloc)
    monkeypatch.setattr(wp, "zeros", no_alloc)
