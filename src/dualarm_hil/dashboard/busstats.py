"""Bus statistics over a sliding window of data time: frames per second by ID and by family, and the bus load.

Every absorbed frame enters the window with its timestamp, ID, family and exact bit length
(:func:`dualarm_hil.bus.bitlen.message_bits`, stuffing and interframe space included); frames older than
``window_s`` or more before "now" leave it. Counts are kept incrementally, so a refresh costs only the evictions.
"""

from __future__ import annotations

from collections import Counter, deque

import can

from dualarm_hil.bus.bitlen import ERROR_FRAME_BITS, message_bits, worst_case_bits

#: Family of frames whose ID the DBC does not define, and of error frames.
UNKNOWN_FAMILY = "(not in DBC)"
ERROR_FAMILY = "(error frames)"


def frame_bits_total(msg: can.Message) -> int:
    """Bits the frame occupied the bus for (IFS included); an error flag and delimiter for an error frame.

    A frame that is not classic CAN 2.0A (29-bit ID, FD) is counted at the worst-case base-format length of
    up to 8 bytes: an estimate for frames this project's bus never carries.
    """
    if msg.is_error_frame:
        return ERROR_FRAME_BITS
    try:
        return message_bits(msg).total
    except ValueError:
        return worst_case_bits(min(int(msg.dlc), 8))


class WindowStats:
    """Frames and bits seen in the last ``window_s`` seconds of data time, by ID and by family."""

    def __init__(self, window_s: float = 1.0) -> None:
        if not window_s > 0:
            raise ValueError(f"the statistics window must be > 0 s, got {window_s!r}")
        self.window_s = float(window_s)
        self._frames: deque[tuple[float, int, str, int]] = deque()
        self.by_id: Counter[int] = Counter()
        self.by_family: Counter[str] = Counter()
        #: The IDs seen in each family (ever), to show how many IDs a family row sums.
        self.family_ids: dict[str, set[int]] = {}
        self.bits = 0

    def add(self, t: float, frame_id: int, family: str, bits: int) -> None:
        """Count one frame (and drop those that fell out of the window ending at ``t``).

        The window stays in timestamp order: a late frame (older than the newest) goes in its place, so that it
        leaves the window when its own time does; one already older than the window is not counted at all."""
        frames = self._frames
        ids = self.family_ids.get(family)
        if ids is None:
            ids = self.family_ids[family] = set()
        ids.add(frame_id)
        if frames and t < frames[-1][0]:
            if t <= frames[-1][0] - self.window_s:
                return
            i = len(frames)
            while i > 0 and frames[i - 1][0] > t:
                i -= 1
            frames.insert(i, (t, frame_id, family, bits))
        else:
            frames.append((t, frame_id, family, bits))
        self.by_id[frame_id] += 1
        self.by_family[family] += 1
        self.bits += bits
        self.evict(t)

    def evict(self, now: float) -> None:
        """Drop frames at or before ``now - window_s``: the window is the half-open (now - window_s, now]."""
        frames = self._frames
        cutoff = now - self.window_s
        by_id, by_family = self.by_id, self.by_family
        while frames and frames[0][0] <= cutoff:
            _, fid, fam, bits = frames.popleft()
            by_id[fid] -= 1
            by_family[fam] -= 1
            self.bits -= bits

    def frames_per_s(self) -> float:
        """All frames in the window, per second."""
        return len(self._frames) / self.window_s

    def rate_by_family(self) -> dict[str, float]:
        """Frames per second of each family seen (0 for a family that fell silent)."""
        return {fam: n / self.window_s for fam, n in self.by_family.items()}

    def rate_by_id(self) -> dict[int, float]:
        """Frames per second of each ID seen (0 for an ID that fell silent)."""
        return {fid: n / self.window_s for fid, n in self.by_id.items()}

    def load(self, bitrate: int) -> float:
        """Fraction of the bus's bit time the window's frames occupied (0..1, above 1 if the log overstates)."""
        return self.bits / (bitrate * self.window_s)
