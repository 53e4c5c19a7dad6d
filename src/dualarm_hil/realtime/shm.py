"""The wires of the real-time HIL in one shared-memory block: the electrical interface of the emulated devices.

One block per run (``multiprocessing.shared_memory``), little-endian, every field 8-byte aligned
(docs/realtime.md draws it). After a 64-byte header come one 128-byte record per joint, per reaction wheel and
per gripper, then the plant-state record. Each record has a *sensor half* (offset 0, written only by the plant)
and a *drive half* (offset 64, written only by the device's controller), so every half has exactly one writer.

Each half is a seqlock: ``seq_start``, the fields, ``seq_end``. The writer stores all three in that order in one
``struct.pack_into`` (ascending addresses); a reader loads ``seq_end``, then the fields, then ``seq_start``, and
keeps the read only if both counters are equal, else it retries. The counter is also the half's sample number
(0 = never written). This relies on stores and loads each staying in program order, which x86-64 (TSO)
guarantees; on weakly ordered CPUs (ARM) it would need barriers that Python cannot issue.
"""

from __future__ import annotations

import os
import struct
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing import resource_tracker, shared_memory

MAGIC = b"DAHILWIR"
VERSION = 1
HEADER = struct.Struct("<8sIIIIIIII Q Q")  # magic, version, joints, wheels, grippers, nq, nv, record, state, size, pid
HEADER_SIZE = 64
RECORD_SIZE = 128
DRIVE_OFFSET = 64
#: Spins of a read that finds the writer mid-write before it yields the CPU, and yields before it gives up
#: and returns the previous consistent sample (a writer descheduled mid-write must not stall its readers).
SPINS_BEFORE_YIELD = 50
MAX_YIELDS = 20


class SharedBlockError(RuntimeError):
    """The block is missing, of another layout, or could not be read consistently."""


class SeqlockHalf:
    """One half-record: ``seq_start, <fields>, seq_end`` at ``offset`` with the fields' struct format.

    The sequence words go through an 8-byte view (``words``: the block cast to unsigned 64-bit), one aligned
    store or load each. They must not go through ``struct.pack_into``, which zeroes its whole target before
    writing it: a reader could then see both words 0 in the middle of a write and take a torn sample for
    "never written". The fields may be packed that way, since the words guard them.
    """

    __slots__ = ("_buf", "_words", "_offset", "_fields", "_fields_off", "_start_i", "_end_i", "_seq", "_last",
                 "contended")

    def __init__(self, buf: memoryview, words: memoryview, offset: int, fields_fmt: str) -> None:
        if offset % 8:
            raise ValueError(f"half-record offset {offset} is not 8-byte aligned")
        self._buf = buf
        self._words = words
        self._offset = offset
        self._fields = struct.Struct(f"<{fields_fmt}")
        if self._fields.size % 8:
            raise ValueError(f"fields {fields_fmt!r} are not a whole number of 8-byte words")
        self._fields_off = offset + 8
        self._start_i = offset // 8
        self._end_i = (offset + 8 + self._fields.size) // 8
        self._seq = words[self._end_i]  # a restarted writer continues the count
        self._last: tuple[int, tuple] = (0, self._fields.unpack(bytes(self._fields.size)))
        #: Reads that found the writer mid-write for too long and returned the previous sample instead.
        self.contended = 0

    @property
    def size(self) -> int:
        """Bytes the half occupies."""
        return 16 + self._fields.size

    def write(self, *values: float | int) -> int:
        """Publish new field values (single writer); returns the new sample number."""
        seq = self._seq + 1
        words = self._words
        words[self._start_i] = seq
        self._fields.pack_into(self._buf, self._fields_off, *values)
        words[self._end_i] = seq
        self._seq = seq
        return seq

    def read(self) -> tuple[int, tuple]:
        """(sample number, fields) of one consistent write; (0, zeros) if never written.

        If the writer stays mid-write through every retry (it was descheduled), the previous consistent sample
        this reader saw is returned and counted in ``contended``.
        """
        words, start_i, end_i = self._words, self._start_i, self._end_i
        unpack, buf, fields_off = self._fields.unpack_from, self._buf, self._fields_off
        for attempt in range(SPINS_BEFORE_YIELD + MAX_YIELDS):
            end = words[end_i]
            values = unpack(buf, fields_off)
            if words[start_i] == end:
                self._last = (end, values)
                return self._last
            if attempt >= SPINS_BEFORE_YIELD:
                os.sched_yield()
        self.contended += 1
        return self._last

    def seq(self) -> int:
        """The sample number of the last completed write."""
        return self._words[self._end_i]


#: Field formats of each half (after seq_start, before seq_end).
SENSOR_FIELDS = "ddq"  # angle [rad], rate [rad/s], sample time [bus ns]
STATIC_FIELDS = struct.Struct("<dq")  # torque limit [N·m], encoder counts per revolution (set at creation)
STATIC_OFFSET = 40
DRIVE_FIELDS = "dq"  # torque [N·m], time written [bus ns]
GRIPPER_SENSOR_FIELDS = "qq"  # closed (0/1), sample time [bus ns]
GRIPPER_DRIVE_FIELDS = "qq"  # command (0 open, 1 close), time written [bus ns]


@dataclass(frozen=True)
class Layout:
    """Counts and sizes of a block."""

    joints: int
    wheels: int
    grippers: int
    nq: int
    nv: int

    @property
    def state_offset(self) -> int:
        """Where the plant-state record starts."""
        return HEADER_SIZE + RECORD_SIZE * (self.joints + self.wheels + self.grippers)

    @property
    def state_fields(self) -> str:
        """The plant-state half: sample time, qpos, qvel."""
        return "q" + "d" * (self.nq + self.nv)

    @property
    def size(self) -> int:
        """Total bytes."""
        return self.state_offset + 16 + struct.calcsize("<" + self.state_fields)


@contextmanager
def _untracked() -> Iterator[None]:
    """Attach without Python 3.11's resource tracker, which would unlink the block when *this* process exits
    (bpo-39959) and start a tracker process in every node; the block's creator alone owns and unlinks it."""
    register = resource_tracker.register
    resource_tracker.register = lambda *args, **kwargs: None  # type: ignore[assignment]
    try:
        yield
    finally:
        resource_tracker.register = register  # type: ignore[assignment]


class WireBlock:
    """A run's shared-memory wires: create it once (the launcher, or a stand-alone plant), attach everywhere else."""

    def __init__(self, shm: shared_memory.SharedMemory, layout: Layout, *, owner: bool) -> None:
        self.shm = shm
        self.layout = layout
        self.owner = owner
        buf = shm.buf
        self._slice = buf[: layout.size]
        self._words = words = self._slice.cast("Q")

        def halves(base: int, n: int, sensor_fmt: str, drive_fmt: str) -> tuple[list[SeqlockHalf], list[SeqlockHalf]]:
            sensor = [SeqlockHalf(buf, words, base + RECORD_SIZE * i, sensor_fmt) for i in range(n)]
            drive = [SeqlockHalf(buf, words, base + RECORD_SIZE * i + DRIVE_OFFSET, drive_fmt) for i in range(n)]
            return sensor, drive

        base = HEADER_SIZE
        self.joint_sensor, self.joint_drive = halves(base, layout.joints, SENSOR_FIELDS, DRIVE_FIELDS)
        base += RECORD_SIZE * layout.joints
        self.wheel_sensor, self.wheel_drive = halves(base, layout.wheels, SENSOR_FIELDS, DRIVE_FIELDS)
        base += RECORD_SIZE * layout.wheels
        self.gripper_sensor, self.gripper_drive = halves(base, layout.grippers, GRIPPER_SENSOR_FIELDS,
                                                         GRIPPER_DRIVE_FIELDS)
        self.state = SeqlockHalf(buf, words, layout.state_offset, layout.state_fields)

    @property
    def name(self) -> str:
        """The block's name (pass it as ``--shm``)."""
        return self.shm.name

    @classmethod
    def create(cls, name: str | None, *, joints: Sequence[tuple[float, int]], wheel_torque_limits: Sequence[float],
               grippers: int, nq: int, nv: int) -> WireBlock:
        """A new zeroed block; ``joints`` gives each joint's (torque limit, encoder counts per revolution)."""
        layout = Layout(len(joints), len(wheel_torque_limits), grippers, nq, nv)
        shm = shared_memory.SharedMemory(name=name, create=True, size=layout.size)
        buf = shm.buf
        # the magic is written last: a process attaching meanwhile sees a zero magic and waits for it
        HEADER.pack_into(buf, 0, bytes(len(MAGIC)), VERSION, layout.joints, layout.wheels, layout.grippers, nq, nv,
                         RECORD_SIZE, layout.state_offset, layout.size, os.getpid())
        for i, (limit, counts) in enumerate(joints):
            STATIC_FIELDS.pack_into(buf, HEADER_SIZE + RECORD_SIZE * i + STATIC_OFFSET, float(limit), int(counts))
        base = HEADER_SIZE + RECORD_SIZE * layout.joints
        for j, limit in enumerate(wheel_torque_limits):
            STATIC_FIELDS.pack_into(buf, base + RECORD_SIZE * j + STATIC_OFFSET, float(limit), 0)
        buf[: len(MAGIC)] = MAGIC
        return cls(shm, layout, owner=True)

    @classmethod
    def attach(cls, name: str, *, timeout_s: float = 0.0) -> WireBlock:
        """Open an existing block, waiting up to ``timeout_s`` for it to appear and for its creator to finish
        writing it (a block still without size or magic is one being created); checks its magic and version."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                with _untracked():
                    shm = shared_memory.SharedMemory(name=name)
                if shm.size < HEADER_SIZE or bytes(shm.buf[: len(MAGIC)]) != bytes(len(MAGIC)):
                    break
                shm.close()  # created, its header not written yet
                what = (f"shared-memory block {name!r} is not a version-{VERSION} wire block (its magic is still "
                        f"zero after {timeout_s} s: its creator never finished writing it)")
            except FileNotFoundError:
                what = f"no shared-memory block {name!r} (is the plant or the launcher running?)"
            except ValueError:  # "cannot mmap an empty file": created, not sized yet
                what = (f"shared-memory block {name!r} is not a version-{VERSION} wire block (still empty after "
                        f"{timeout_s} s)")
            if time.monotonic() >= deadline:
                raise SharedBlockError(what) from None
            time.sleep(0.05)
        try:
            magic, version, nj, nw, ng, nq, nv, record, state_off, size, _pid = HEADER.unpack_from(shm.buf, 0)
        except struct.error:
            shm.close()
            raise SharedBlockError(f"shared-memory block {name!r} is too small to be a wire block") from None
        layout = Layout(nj, nw, ng, nq, nv)
        if magic != MAGIC or version != VERSION or record != RECORD_SIZE or state_off != layout.state_offset \
                or size != layout.size or shm.size < size:
            shm.close()
            raise SharedBlockError(f"shared-memory block {name!r} is not a version-{VERSION} wire block "
                                   f"(magic {magic!r}, version {version})")
        return cls(shm, layout, owner=False)

    def static(self, kind: str, index: int) -> tuple[float, int]:
        """(torque limit, encoder counts per revolution) of joint or wheel ``index``."""
        base = HEADER_SIZE if kind == "joint" else HEADER_SIZE + RECORD_SIZE * self.layout.joints
        limit, counts = STATIC_FIELDS.unpack_from(self.shm.buf, base + RECORD_SIZE * index + STATIC_OFFSET)
        return float(limit), int(counts)

    def close(self) -> None:
        """Detach; the owner also unlinks the block (idempotent)."""
        for halves in (self.joint_sensor, self.joint_drive, self.wheel_sensor, self.wheel_drive,
                       self.gripper_sensor, self.gripper_drive):
            halves.clear()
        self.state = None  # type: ignore[assignment]
        self._words.release()
        self._slice.release()
        self.shm.close()
        if self.owner:
            self.owner = False
            try:
                self.shm.unlink()
            except FileNotFoundError:
                pass

    def __enter__(self) -> WireBlock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
