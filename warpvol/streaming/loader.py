"""The prefetch thread: reads requested bricks (with their apron) from the store off the render thread.

The render thread hands it page-table entries (:meth:`BrickLoader.request`) and takes finished
bricks back before its next frame (:meth:`BrickLoader.collect`); it never waits unless told to.
Reads go through :meth:`MultiscaleVolume.read_brick`, so a lost or damaged chunk raises its
:class:`~warpvol.StoreError` — handed to the render thread, which raises it: never a silently
empty brick. Every read is logged (:attr:`BrickLoader.log`) with its bytes.
"""

from __future__ import annotations

import queue
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .kernel import APRON


class BrickLoader:
    """Reads bricks of ``ms`` on ``workers`` threads; ``table`` maps entries to (level, brick)."""

    def __init__(self, ms, table, workers: int = 4):
        self.ms = ms
        self.table = table
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="warpvol-prefetch")
        self._done: queue.Queue = queue.Queue()
        self._lock = threading.Lock()
        self.in_flight: set[int] = set()
        #: (level, (bz, by, bx)) of every brick read, in order.
        self.log: list[tuple[int, tuple[int, int, int]]] = []
        self.bytes_read = 0

    def request(self, entries) -> None:
        """Start reading these entries (those already in flight are not read twice)."""
        for e in entries:
            e = int(e)
            with self._lock:
                if e in self.in_flight:
                    continue
                self.in_flight.add(e)
            self._pool.submit(self._read, e)

    def _read(self, entry: int) -> None:
        level, b = self.table.brick(entry)
        try:
            data = self.ms.read_brick(level, b, apron=APRON, pad=True)
            if data.dtype.kind == "f" and not np.all(np.isfinite(data)):
                bad = int(np.count_nonzero(~np.isfinite(data)))
                raise ValueError(f"{self.ms.metadata.get('source')}: level {level}, brick {b} (with its apron) holds "
                                 f"{bad} NaN or infinite voxels, which the renderer cannot sample; replace them in "
                                 "the store (e.g. np.nan_to_num before wv.save_ome_zarr)")
        except BaseException as exc:  # handed to the render thread, which raises it
            self._done.put((entry, None, exc))
            return
        with self._lock:
            self.log.append((level, b))
            self.bytes_read += data.nbytes
        self._done.put((entry, data, None))

    def collect(self, wait: bool = False, timeout: float | None = None) -> list[tuple[int, object]]:
        """Finished (entry, brick) pairs; with ``wait``, until nothing is in flight."""
        out = []
        while True:
            with self._lock:
                busy = bool(self.in_flight)
            if not busy:
                break
            try:
                entry, data, exc = self._done.get(block=wait, timeout=timeout if wait else None)
            except queue.Empty:
                break
            with self._lock:
                self.in_flight.discard(entry)
            if exc is not None:
                raise exc
            out.append((entry, data))
        return out

    def in_flight_entries(self):
        """The entries being read now, an int64 array."""
        with self._lock:
            return np.fromiter(self.in_flight, dtype=np.int64, count=len(self.in_flight))

    @property
    def pending(self) -> int:
        with self._lock:
            return len(self.in_flight)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
