"""What DDS's publication sequence numbers say about a recorded topic's loss. No ROS in here."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass
class ReceptionStats:
    """What one topic's publication sequence numbers say about loss.

    DDS numbers each publisher's messages 1, 2, 3, ... and hands the number
    to the subscriber with each message. With one publisher per topic (as in
    hipwalk) a gap is a lost message and ``first - 1`` messages were sent
    before the recorder heard the publisher. With several publishers the
    numbers interleave and ``ordered`` turns False (counts stay valid).
    """

    received: int = 0
    first: int | None = None
    last: int | None = None
    gaps: int = 0           # messages missing between first and last
    ordered: bool = True

    def update(self, sequence: int | None) -> None:
        """Count one received message with its publication sequence number (None: unknown)."""
        self.received += 1
        if sequence is None or sequence <= 0:
            self.ordered = False
            return
        if self.last is None:
            self.first = self.last = sequence
            return
        if sequence > self.last:
            self.gaps += sequence - self.last - 1
            self.last = sequence
        else:
            self.ordered = False

    def as_dict(self) -> dict[str, Any]:
        """Plain values: received, first/last publication number, lost before/within, ordered."""
        ordered = self.ordered and self.first is not None
        return {
            "received": self.received,
            "first_publication": self.first,
            "last_publication": self.last,
            "missed_before_first": (self.first - 1) if ordered else None,
            "lost_between": self.gaps if ordered else None,
            "ordered": ordered,
        }
