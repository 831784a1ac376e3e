"""A single-writer, single-reader channel in shared memory (a seqlock): the newest message wins.

Layout, float64: ``[seq, n, meta[0..M), payload[0..capacity)]``. The writer makes ``seq`` odd,
writes, then makes it even; the reader copies and keeps the copy only if ``seq`` was even and
unchanged across the copy (x86 keeps stores in program order; a torn read is retried). Neither
side ever blocks or takes a lock, so the servo process cannot be held up by the policy process.
"""

from __future__ import annotations

from multiprocessing import shared_memory

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
_HDR = 2


class Channel:
    """``meta_size`` floats of metadata and up to ``capacity`` floats of payload per message."""

    def __init__(self, meta_size: int, capacity: int) -> None:
        self.meta_size, self.capacity = meta_size, capacity
        size = 8 * (_HDR + meta_size + capacity)
        self._shm = shared_memory.SharedMemory(create=True, size=size)
        self._buf: FloatArray = np.ndarray((_HDR + meta_size + capacity,), dtype=np.float64, buffer=self._shm.buf)
        self._buf[:] = 0.0
        self._seen = 0.0

    def write(self, meta: FloatArray | list[float] | tuple[float, ...], payload: FloatArray | None = None) -> None:
        """Publish one message (``payload`` is flattened; at most ``capacity`` floats)."""
        b = self._buf
        n = 0 if payload is None else int(payload.size)
        if n > self.capacity:
            raise ValueError(f"message of {n} floats exceeds the channel's capacity of {self.capacity}")
        seq = b[0]
        b[0] = seq + 1.0  # odd: being written
        b[1] = n
        m = _HDR + self.meta_size
        b[_HDR:m] = meta
        if payload is not None:
            b[m : m + n] = payload.ravel()
        b[0] = seq + 2.0

    def read(self, new_only: bool = True, tries: int = 50) -> tuple[FloatArray, FloatArray] | None:
        """The newest message as copies (meta, payload); None when there is none newer than the last
        one read (``new_only``), nothing was ever written, or no consistent copy came in ``tries``."""
        b = self._buf
        m = _HDR + self.meta_size
        for _ in range(tries):
            s1 = b[0]
            if s1 == 0.0 or (new_only and s1 == self._seen):
                return None
            if int(s1) % 2:
                continue
            n = int(b[1])
            meta = b[_HDR:m].copy()
            payload = b[m : m + n].copy()
            if b[0] == s1:
                self._seen = s1
                return meta, payload
        return None

    def close(self, unlink: bool = False) -> None:
        self._buf = np.zeros(0)  # drop the view first: shared memory with exported pointers cannot close
        self._shm.close()
        if unlink:
            self._shm.unlink()
