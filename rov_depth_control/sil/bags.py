"""
Reading the run's bags.

What is on disk already, the sequence numbers the recorder stored, what it reported as missed,
and the experiment's window of the series.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, List, Mapping

from .. import topics


def recorded_topics(bag_dir: Path) -> Dict[str, int]:
    """
    Messages per topic already on disk in a bag being recorded (its flushed chunks).

    Reads the growing .mcap with the repair module's tolerant scanner: it stops
    at the first incomplete record, which is where the recorder is writing.
    """
    from mcap.records import Channel, Message

    from ..bag.repair import ScanResult, scan_mcap
    counts: Dict[str, int] = {}
    channels: Dict[int, str] = {}
    for path in sorted(Path(bag_dir).glob('*.mcap')):
        try:
            for rec in scan_mcap(path, ScanResult()):
                if isinstance(rec, Channel):
                    channels[rec.id] = rec.topic
                elif isinstance(rec, Message) and rec.channel_id in channels:
                    topic = channels[rec.channel_id]
                    counts[topic] = counts.get(topic, 0) + 1
        except Exception:  # not written yet, or half a header: nothing on disk so far
            continue
    return counts


def bag_sequences(bag_dir: Path) -> Dict[str, List[int]]:
    """Return the publishers' sequence numbers the recorder stored with each message, per topic."""
    from mcap.reader import make_reader
    out: Dict[str, List[int]] = {}
    for path in sorted(Path(bag_dir).glob('*.mcap')):
        with open(path, 'rb') as f:
            for _schema, channel, message in make_reader(f).iter_messages():
                out.setdefault(channel.topic, []).append(message.sequence)
    return out


def recorder_report(custom_data: Mapping[str, str]) -> Dict[str, Any]:
    """
    Return what the recorder itself counted as missed (the bag's custom_data), if it said.

    The form is ``{'missed': total, 'sequence_gaps': {topic: n}}``.
    """
    prefix = 'rov_depth_control.recorder.'
    missed = custom_data.get(prefix + 'missed_messages')
    gaps = custom_data.get(prefix + 'sequence_gaps')
    return {'missed': None if missed is None else int(missed),
            'sequence_gaps': json.loads(gaps) if gaps else {}}


def trim(series: Mapping[str, Any], start_ns: int, end_ns: int) -> Dict[str, Any]:
    """
    Return the experiment's window [start, end) of every series.

    Each also keeps the latest sample at or before ``start`` (the depth the first control tick
    used).
    """
    import numpy as np

    from ..analysis.series import Series

    out = {}
    for topic, s in series.items():
        st = np.asarray(s.stamp_ns)
        i0 = max(0, int(np.searchsorted(st, start_ns, side='right')) - 1)
        # The reference defines the experiment's window: nothing of it before t = 0.
        if i0 < st.size and st[i0] < start_ns and topic in topics.REFERENCE_TOPICS:
            i0 += 1
        i1 = int(np.searchsorted(st, end_ns, side='left'))
        out[topic] = Series(st[i0:i1], np.asarray(s.value)[i0:i1],
                            None if s.recv_ns is None else np.asarray(s.recv_ns)[i0:i1])
    return out
