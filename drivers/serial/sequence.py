"""Sequence numbers on the link: which frames are new, lost, replayed or stale.

Both directions number their frames with a u32 that wraps; comparisons use serial-number
arithmetic (RFC 1982), so "newer" means less than half the space ahead. Pure code.

A jump of more than :data:`MAX_JUMP` is not adopted: one frame with a valid CRC and a
number 2³⁰ ahead (a forged or bit-rotted frame CRC-16 let through) used to become the newest,
and every genuine frame after it was then "old" for good. A peer that really starts over
(its numbering desynchronised) is re-adopted after :data:`RESYNC_RUN` frames in a row that
are consecutive among themselves — longer than the host's driver heartbeat (5 ticks), so a
desynchronised link always stops the session first, and it recovers without a restart.
"""

from __future__ import annotations

SEQ_MODULUS = 1 << 32
SEQ_OK = "ok"
SEQ_GAP = "gap"
SEQ_DUPLICATE = "duplicate"
SEQ_OLD = "old"
SEQ_FAR = "far"
SEQ_RESYNC = "resync"
MAX_JUMP = 1024
"""Most frames a gap may skip (about 1 s of STATEs at 1 kHz; the heartbeat stops a session
long before)."""
RESYNC_RUN = 8
"""Rejected frames in a row, each one after the other, that re-adopt the peer's numbering."""


class SequenceTracker:
    """Classifies incoming sequence numbers against the newest accepted one (mod 2³²).

    ``check(seq)`` returns ``"ok"`` (the next one, or the first ever), ``"gap"`` (newer,
    with ``seq − last − 1`` lost, at most :data:`MAX_JUMP`; accepted), ``"duplicate"`` (the
    newest again: a replay), ``"old"`` (behind the newest: stale or replayed), ``"far"``
    (more than :data:`MAX_JUMP` ahead: not adopted) or ``"resync"`` (the last of
    :data:`RESYNC_RUN` rejected frames that count on from each other: the peer's numbering
    is adopted again; accepted). Only ok, gap and resync advance the newest.
    """

    def __init__(self) -> None:
        self.last: int | None = None
        self.ok = 0
        self.gaps = 0
        self.dropped = 0
        """Sequence numbers skipped over by gaps (frames lost on the way)."""
        self.duplicates = 0
        self.old = 0
        self.far = 0
        self.resyncs = 0
        self._run_last: int | None = None
        self._run = 0

    def reset(self) -> None:
        self.last = None
        self._run_last = None
        self._run = 0

    def _rejected(self, seq: int, verdict: str) -> str:
        """Count a rejected ``seq`` towards a run that would re-adopt the peer."""
        run_last = self._run_last
        self._run = (
            self._run + 1 if run_last is not None and seq == (run_last + 1) % SEQ_MODULUS else 1
        )
        self._run_last = seq
        if self._run >= RESYNC_RUN:
            self.last = seq
            self._run_last = None
            self._run = 0
            self.resyncs += 1
            return SEQ_RESYNC
        return verdict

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
            self._run_last = None
            return SEQ_OK
        if diff == 0:
            self.duplicates += 1
            return SEQ_DUPLICATE
        if diff <= MAX_JUMP:
            self.last = seq
            self.gaps += 1
            self.dropped += diff - 1
            self._run_last = None
            return SEQ_GAP
        if diff < SEQ_MODULUS // 2:
            self.far += 1
            return self._rejected(seq, SEQ_FAR)
        self.old += 1
        return self._rejected(seq, SEQ_OLD)
