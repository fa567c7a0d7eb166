"""Sequence numbers on the link: which frames are new, lost, replayed or stale.

Both directions number their frames with a u32 that wraps; comparisons use serial-number
arithmetic (RFC 1982), so "newer" means less than half the space ahead. Pure code.
"""

from __future__ import annotations

SEQ_MODULUS = 1 << 32
SEQ_OK = "ok"
SEQ_GAP = "gap"
SEQ_DUPLICATE = "duplicate"
SEQ_OLD = "old"


class SequenceTracker:
    """Classifies incoming sequence numbers against the newest accepted one (mod 2³²).

    ``check(seq)`` returns ``"ok"`` (the next one, or the first ever), ``"gap"`` (newer,
    with ``seq − last − 1`` lost; accepted), ``"duplicate"`` (the newest again: a replay)
    or ``"old"`` (behind the newest: stale or replayed). Only ok and gap advance the newest.
    """

    def __init__(self) -> None:
        self.last: int | None = None
        self.ok = 0
        self.gaps = 0
        self.dropped = 0
        """Sequence numbers skipped over by gaps (frames lost on the way)."""
        self.duplicates = 0
        self.old = 0

    def reset(self) -> None:
        self.last = None

    def check(self, seq: int) -> str:
        last = self.last
        if last is None:
            self.last = seq
            self.ok += 1
            return SEQ_OK
        diff = (seq - last) % SEQ_MODULUS
        if diff == 1:
            self.last = seq
            self.ok += 1
            return SEQ_OK
        if diff == 0:
            self.duplicates += 1
            return SEQ_DUPLICATE
        if diff < SEQ_MODULUS // 2:
            self.last = seq
            self.gaps += 1
            self.dropped += diff - 1
            return SEQ_GAP
        self.old += 1
        return SEQ_OLD
