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


def _attach(name: str) -> shared_memory.SharedMemory:
    """Open an existing block in another process. A spawned process shares its parent's resource
    tracker, where the block is registered already: the creator alone unlinks it."""
    return shared_memory.SharedMemory(name=name)


class Channel:
    """``meta_size`` floats of metadata and up to ``capacity`` floats of payload per message. Pickling
    it (to a spawned process) passes the block's name: the other side attaches to the same memory."""

    def __init__(self, meta_size: int, capacity: int, _name: str | None = None) -> None:
        self.meta_size, self.capacity = meta_size, capacity
        n = _HDR + meta_size + capacity
        self._shm = shared_memory.SharedMemory(create=True, size=8 * n) if _name is None else _attach(_name)
        self._buf: FloatArray = np.ndarray((n,), dtype=np.float64, buffer=self._shm.buf)
        if _name is None:
            self._buf[:] = 0.0
        self._seen = 0.0

    def __reduce__(self) -> tuple[type[Channel], tuple[int, int, str]]:
        return Channel, (self.meta_size, self.capacity, self._shm.name)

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


class SharedFloats:
    """A few float64 slots in shared memory, each written by one side: an aligned 8-byte store or
    load is atomic on x86-64, so a slot needs no lock (the heartbeat time, a message counter)."""

    def __init__(self, n: int, _name: str | None = None) -> None:
        self.n = n
        self._shm = shared_memory.SharedMemory(create=True, size=8 * n) if _name is None else _attach(_name)
        self.values: FloatArray = np.ndarray((n,), dtype=np.float64, buffer=self._shm.buf)
        if _name is None:
            self.values[:] = 0.0

    def __reduce__(self) -> tuple[type[SharedFloats], tuple[int, str]]:
        return SharedFloats, (self.n, self._shm.name)

    def close(self, unlink: bool = False) -> None:
        self.values = np.zeros(0)
        self._shm.close()
        if unlink:
            self._shm.unlink()
