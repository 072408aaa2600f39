"""Placing slabs when a worker leaves while its slab is being sent (warpvol.distributed): the
scatter fails before the scheduler lists the worker as gone; the slabs go to the others."""

from types import SimpleNamespace

import pytest

from warpvol.distributed.renderer import DistributedRenderer


def fake(workers, fails):
    """A stand-in renderer: ``fails`` is the set of workers whose scatter raises (they just left)."""
    self = SimpleNamespace(slabs=[SimpleNamespace(index=i) for i in range(4)], _owners={}, _scattered={}, sent=[])

    def assign(gone=frozenset()):
        live = [w for w in workers if w not in gone]
        for i, a in list(self._owners.items()):
            if a not in live:
                del self._owners[i]
        for k, sl in enumerate(self.slabs):
            self._owners.setdefault(sl.index, live[k % len(live)])
        return self._owners

    def source(sl, owner):
        if owner in fails:
            raise KeyError(owner)  # what distributed's scatter raises for a worker it no longer has
        self.sent.append((sl.index, owner))
        return f"data{sl.index}@{owner}"

    self._assign, self._slab_source = assign, source
    return self


def test_a_worker_that_leaves_mid_scatter_is_left_out():
    r = fake(["a", "b", "c"], fails={"b"})
    owners, sources = DistributedRenderer._place(r)
    assert "b" not in owners.values() and set(owners) == {0, 1, 2, 3}
    assert all(sources[i] == f"data{i}@{owners[i]}" for i in owners)


def test_a_cluster_that_keeps_failing_is_an_error_not_a_hang():
    r = fake(["a", "b", "c", "d", "e"], fails={"a", "b", "c", "d", "e"})
    with pytest.raises(RuntimeError, match="keeps losing workers"):
        DistributedRenderer._place(r)
