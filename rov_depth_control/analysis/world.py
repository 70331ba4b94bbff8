"""
The world's start of a run: when the simulated plant's t = 0 was, against the reference's.

The plant (nodes/plant.py) holds the vehicle until the first reference and
says so on /rov/plant/status; a run means what the in-process run means only
if its world and its reference share t = 0.
"""

from __future__ import annotations

from typing import Any, Dict, Optional, Sequence, Tuple

from .. import topics
from ..core.schedule import NS


def world_start(statuses: Sequence[Tuple[int, str]], start_ns: Optional[int]
                ) -> Dict[str, Any]:
    """
    Return the simulated plant's start of its world, from its status messages.

    Parameters
    ----------
    statuses : sequence of (int, str)
        (receive time [ns], text) of each /rov/plant/status message, in order.
    start_ns : int or None
        The first reference sample's stamp (the scenario's t = 0).

    Returns
    -------
    dict
        ``t0_ns`` (the world's t = 0, None if it never started), ``held_s``
        (how long the vehicle was held before it) and ``offset_s`` (t0 minus
        the first reference stamp [s]; 0 when the world started with the reference).

    Examples
    --------
    >>> text = topics.plant_running_status(12 * NS + 5, 'first reference', 2.5)
    >>> world_start([(0, 'holding'), (1, text)], 12 * NS + 5)
    {'t0_ns': 12000000005, 'held_s': 2.5, 'offset_s': 0.0}

    """
    for _, text in statuses:
        parsed = topics.parse_plant_running_status(text)
        if parsed is not None:
            t0, held = parsed
            return {'t0_ns': t0, 'held_s': held,
                    'offset_s': None if start_ns is None else (t0 - start_ns) / NS}
    return {'t0_ns': None, 'held_s': None, 'offset_s': None}


def world_text(world: Dict[str, Any]) -> str:
    """Return a phrase: where the world's t = 0 was and how long the vehicle was held."""
    if world['t0_ns'] is None:
        return 'the simulated plant never started its world (holding)'
    t0 = world['t0_ns']
    if world['offset_s'] == 0:
        where = 'the first reference sample'
    elif world['offset_s'] is None:
        where = 'no reference recorded'
    else:
        where = f"{world['offset_s'] * 1e3:+.1f} ms from the first reference sample"
    return (f't = 0 at stamp {topics.stamp_text(t0)} s ({where}), '
            f"held {world['held_s']:.3f} s before")
