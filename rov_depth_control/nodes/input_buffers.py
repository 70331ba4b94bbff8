"""Samples that arrive on several topics, assembled by header stamp (StampedRecords)."""

from __future__ import annotations

import bisect
import math
from typing import Dict, List, Optional, Sequence, Tuple


def finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class StampedRecords:
    """
    Samples that arrive on several topics, assembled by header stamp.

    The plant publishes depth, velocity and acceleration of one sample as
    separate messages with one stamp; their cross-topic arrival order is not
    guaranteed, so a record is usable once every field of its stamp is in.
    Only the newest ``capacity`` stamps are kept.

    Parameters
    ----------
    fields : names of the record's fields
    capacity : stamps kept
    topics : the topic of each field, in ``fields`` order (for :meth:`lacking`)

    """

    def __init__(self, fields: Sequence[str], capacity: int = 512,
                 topics: Optional[Sequence[str]] = None):
        self.fields = tuple(fields)
        self.capacity = int(capacity)
        self.topics: Dict[str, str] = dict(zip(self.fields, topics or ()))
        self._stamps: List[int] = []
        self._records: Dict[int, Dict[str, float]] = {}

    def put(self, t_ns: int, field: str, value: float) -> None:
        rec = self._records.get(t_ns)
        if rec is None:
            if self._stamps and len(self._stamps) >= self.capacity and t_ns < self._stamps[0]:
                return  # older than everything kept: useless
            rec = self._records[t_ns] = {}
            bisect.insort(self._stamps, t_ns)
            while len(self._stamps) > self.capacity:
                del self._records[self._stamps.pop(0)]
        rec[field] = value

    def get(self, t_ns: int) -> Optional[Tuple[float, ...]]:
        """Return the complete record stamped exactly ``t_ns``, or None."""
        rec = self._records.get(t_ns)
        if rec is None or len(rec) < len(self.fields):
            return None
        return tuple(rec[f] for f in self.fields)

    def missing(self, t_ns: int) -> List[str]:
        """Return the fields of the record stamped ``t_ns`` not received yet."""
        rec = self._records.get(t_ns, {})
        return [f for f in self.fields if f not in rec]

    def lacking(self, t_ns: int) -> List[str]:
        """Return the topics of :meth:`missing` (``topics`` given at construction)."""
        return [self.topics[f] for f in self.missing(t_ns)]

    def latest(self, at_or_before: Optional[int] = None, finite_only: bool = True
               ) -> Optional[Tuple[int, Tuple[float, ...]]]:
        """(stamp, values) of the newest complete record at or before a time, or None."""
        i = len(self._stamps) if at_or_before is None else bisect.bisect_right(
            self._stamps, at_or_before)
        while i > 0:
            i -= 1
            t = self._stamps[i]
            values = self.get(t)
            if values is not None and (not finite_only or finite(*values)):
                return t, values
        return None

    def prune(self, before_ns: int) -> None:
        """Forget every stamp older than ``before_ns``."""
        i = bisect.bisect_left(self._stamps, before_ns)
        for t in self._stamps[:i]:
            del self._records[t]
        del self._stamps[:i]

    def __len__(self) -> int:
        return len(self._stamps)
