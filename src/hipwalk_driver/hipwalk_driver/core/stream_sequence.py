"""The sensor stream's sequence numbers: next, gap, restart, duplicate or stale (no ROS).

The Arduino's ``seq`` counts +1 per frame from 0 at its reset, modulo 2^32.
A step of 1 is the next frame; a step forward (modulo 2^32, less than 2^31)
is a gap of lost frames; a restart is recognised by the Arduino's own signal,
a frame without STATUS_CONFIGURED whose ``seq`` does not follow, after
configured frames (or going back); anything else that does not follow is
stale. The published sequence is ``seq`` plus an epoch offset, modulo 2^32
as ``HipSensors.sequence`` (uint32): +1 per frame, wrapping from 2^32 - 1 to
0 like the Arduino's own counter; at a restart it continues at the last
published + 1. :class:`SequenceTracker` holds that state for the serial link
(:mod:`hipwalk_driver.core.link`).
"""
from __future__ import annotations

from hipwalk_driver.core import codec

_U32 = 0xFFFFFFFF
#: A sequence step (modulo 2^32) this large or larger goes back, a smaller one forward.
_HALF = 1 << 31
#: Consecutive stale frames counting up by one from each other that make the link
#: follow them (0.1 s at 1 kHz): the Arduino restarted and was configured again
#: before a frame of its unconfigured start got through (see SequenceTracker.verdict).
RESYNC_FRAMES = 100


class SequenceTracker:
    """The last accepted frame's ``seq``, and the published sequence's epoch."""

    def __init__(self) -> None:
        self.last_seq: int | None = None      # the Arduino's seq of the last accepted frame
        self._last_t_us: int | None = None
        self._last_configured = False         # the last accepted frame had STATUS_CONFIGURED
        self._stale_run = 0                   # consecutive stale frames, each +1 from the one before
        self._stale_run_seq = 0
        self._epoch_base = 0
        self.last_published: int | None = None

    def verdict(self, frame: codec.SensorFrame, reopened: bool) -> str:
        """What ``frame`` is to the stream, by its ``seq`` and status.

        ``reopened``: no frame was accepted since the port was opened again
        (the link is WAITING).

        'first' (no frame before), 'next' (+1), 'gap' (forward by more: frames
        lost), 'resumed' (forward, the first frame after the port was opened
        again: the outage's frames are not counted as lost), 'restart',
        'duplicate' (the last accepted frame's ``seq`` and ``t_us`` again) or
        'stale'. Steps are modulo 2^32 (the counter wraps); one of 2^31 or more
        goes back.

        A restart is recognised by the Arduino's own signal: after a reset
        STATUS_CONFIGURED is clear and ``seq`` starts again at 0. So a frame
        without the flag whose ``seq`` does not follow is a restart if the
        frame before it was configured or its ``seq`` went back (forward, after
        unconfigured frames: frames lost before the configuration took). While
        the Arduino says it is configured, a ``seq`` that does not follow is no
        restart: stale (a replayed or stuck buffer), dropped. Two exceptions,
        for a configured frame that goes back: the first frame after the port
        was opened again (the input was flushed at the opening, so it cannot
        be stale, and the configuration sent then may have reached a restarted
        Arduino before its first frame did), and :data:`RESYNC_FRAMES` stale
        frames in a row each +1 from the one before (the Arduino was configured
        again before any of its unconfigured frames got through, e.g. by a
        changed configuration sent while it restarted): both are restarts.
        """
        last = self.last_seq
        if last is None:
            return "first"
        step = (frame.seq - last) & _U32
        if step == 0 and frame.t_us == self._last_t_us:
            return "duplicate"
        if step == 1:
            return "next"
        back = step == 0 or step >= _HALF
        if not frame.status & codec.STATUS_CONFIGURED:
            if self._last_configured or back:
                return "restart"
        elif back and not reopened:
            if self._stale_run and frame.seq == (self._stale_run_seq + 1) & _U32:
                self._stale_run += 1
            else:
                self._stale_run = 1
            self._stale_run_seq = frame.seq
            return "restart" if self._stale_run >= RESYNC_FRAMES else "stale"
        elif back:
            return "restart"
        return "resumed" if reopened else "gap"

    def lost(self, frame: codec.SensorFrame) -> int:
        """Frames missing before ``frame`` (a 'gap'; modulo 2^32)."""
        return (frame.seq - self.last_seq - 1) & _U32

    def accept(self, frame: codec.SensorFrame, verdict: str) -> int:
        """Take ``frame`` (not a duplicate or stale one) into the stream; its published sequence.

        At a 'restart' a new epoch begins: the published sequence goes on from
        the last one.
        """
        self._stale_run = 0
        if verdict == "restart":
            self._epoch_base = ((self.last_published or 0) + 1 - frame.seq) & _U32
        self.last_seq = frame.seq
        self._last_t_us = frame.t_us
        self._last_configured = bool(frame.status & codec.STATUS_CONFIGURED)
        sequence = (self._epoch_base + frame.seq) & _U32
        self.last_published = sequence
        return sequence

    def wire_seq(self, sequence: int) -> int:
        """The Arduino's ``seq`` of the published ``sequence`` (for a command answering it)."""
        return (sequence - self._epoch_base) & _U32
