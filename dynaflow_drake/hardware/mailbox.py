"""Shared memory between the diagram's process and the link's: records that neither side ever waits for.

Each `Record` is a seqlock: the one writer makes the sequence odd, writes the values, stores a
CRC-32 of (sequence, values) and makes the sequence even again; a reader copies the values and
keeps them only if the sequence was even and unchanged and the CRC matches, otherwise it tries
again or, after a few tries, returns None (the caller keeps what it had). The CRC also catches a
torn copy on a CPU that reorders stores (x86-64 does not, ARM may), where a bare seqlock would need
memory barriers Python cannot issue.

The memory is a `multiprocessing.RawArray` handed to the `spawn`ed link process as an argument
(an anonymous mapping: no name in /dev/shm to leak if a process is killed).
"""

from __future__ import annotations

import ctypes
import multiprocessing
import zlib

import numpy as np

HEADER_WORDS = 2  # uint64: sequence, CRC
READ_TRIES = 4
COMMAND_SIZE = 4 + 12  # stamp, has action, e-stop, request, action (12)
STATE_SLOT = 2 + 50  # index, arrival time, low_state (50)


class Record:
    """`n` float64 values at byte `offset` of `buf`, one writer, any readers."""

    def __init__(self, buf, offset: int, n: int):
        self._head = np.frombuffer(buf, np.uint64, HEADER_WORDS, offset)
        self._data = np.frombuffer(buf, np.float64, n, offset + 8 * HEADER_WORDS)

    @staticmethod
    def nbytes(n: int) -> int:
        return 8 * (HEADER_WORDS + n)

    def write(self, values) -> None:
        seq = int(self._head[0]) + 1
        self._head[0] = seq  # odd: being written
        self._data[:] = values
        self._head[1] = zlib.crc32(self._data, (seq + 1) & 0xFFFFFFFF)
        self._head[0] = seq + 1

    def read(self) -> np.ndarray | None:
        """A consistent copy of the values, or None (never written, or being written on every try)."""
        for _ in range(READ_TRIES):
            seq = int(self._head[0])
            data = self._data.copy()
            crc = int(self._head[1])
            if not seq & 1 and seq and seq == int(self._head[0]) and crc == zlib.crc32(data, seq & 0xFFFFFFFF):
                return data
        return None


class Mailbox:
    """The link's shared memory: a command record (diagram -> link), a status record and a ring of
    `ring` state slots (link -> diagram). Picklable only as an argument of the process it is shared with."""

    def __init__(self, ring: int, status_size: int, raw=None):
        self.ring, self.status_size = ring, status_size
        sizes = [COMMAND_SIZE, status_size] + [STATE_SLOT] * ring
        self.raw = raw if raw is not None else multiprocessing.get_context("spawn").RawArray(
            ctypes.c_uint8, sum(Record.nbytes(n) for n in sizes))
        offsets = np.cumsum([0] + [Record.nbytes(n) for n in sizes])
        records = [Record(self.raw, int(o), n) for o, n in zip(offsets, sizes)]
        self.command, self.status, self.slots = records[0], records[1], records[2:]
        self._written = 0  # writer side: states written so far
        self._next = 0  # reader side: the next state index to take
        self.lost = 0  # reader side: states overwritten before they were taken

    def __reduce__(self):
        return Mailbox, (self.ring, self.status_size, self.raw)

    def put_state(self, t: float, low_state: np.ndarray) -> None:
        """Writer: one more state (the oldest is overwritten once the ring is full)."""
        n = self._written
        self.slots[n % self.ring].write(np.concatenate(([n, t], low_state)))
        self._written = n + 1

    def take_states(self) -> list[tuple[float, np.ndarray]]:
        """Reader: (arrival time, low_state) of each state written since the last call, oldest first."""
        out = []
        while True:
            slot = self.slots[self._next % self.ring].read()
            if slot is None or int(slot[0]) < self._next:  # not written yet (or being written: next call)
                return out
            if int(slot[0]) > self._next:  # lapped: skip to the oldest slot still there
                oldest = int(slot[0]) - self.ring + 1
                self.lost += oldest - self._next
                self._next = oldest
                continue
            out.append((float(slot[1]), slot[2:]))
            self._next += 1
