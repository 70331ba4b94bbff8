#!/usr/bin/env python3
"""
Draw the shipped Foxglove layout's panels from a bag, to see what the layout shows without the app.

``python scripts/layout_preview.py BAG_DIR OUT.png``: each panel of
``rov_depth_control/data/foxglove_layout.json`` in its place, every curve read
from the bag by the panel's message path (decoded with mcap_ros2, as the app
decodes the bag's ros2msg schemas), on its header stamp from the first
reference sample. The phase portrait's input is the layout's user script
(z - z_d and its rate at each depth sample against the newest reference),
evaluated here in Python; the status panel marks each status change.
"""

import argparse
import json
from pathlib import Path
import sys

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402

from rov_depth_control import topics  # noqa: E402
from rov_depth_control.live import LAYOUT_PATH  # noqa: E402
from rov_depth_control.live.layout import ERROR_INPUTS, ERROR_TOPIC, field_value, panels  # noqa


def read_bag(bag_dir: Path, wanted):
    """Return topic -> [(log time, stamp or None, decoded message)] of the bag's MCAP file."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = {t: [] for t in wanted}
    for path in sorted(Path(bag_dir).glob('*.mcap')):
        with open(path, 'rb') as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _, channel, message, msg in reader.iter_decoded_messages(topics=list(wanted)):
                header = getattr(msg, 'header', None)
                stamp = None if header is None else (header.stamp.sec * 10**9
                                                     + header.stamp.nanosec)
                out[channel.topic].append((message.log_time, stamp, msg))
    return out


def tracking_error(msgs):
    """Return what the layout's user script computes: (stamp, z_err, z_err_dot) per sample."""
    events = sorted((log, topic, msg) for topic in ERROR_INPUTS
                    for log, _, msg in msgs[topic])
    latest, out = {}, []
    for _, topic, msg in events:
        if topic == topics.DEPTH:
            if len(latest) == 3:
                stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                out.append((stamp, msg.point.z - latest[topics.REF_DEPTH],
                            latest[topics.VELOCITY] - latest[topics.REF_VELOCITY]))
        else:
            latest[topic] = field_value(msg, topics.BY_NAME[topic].field)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('bag', type=Path, help='a bag directory (rov-depth sil: DIR/<case>)')
    parser.add_argument('out', type=Path, help='the PNG to write')
    args = parser.parse_args(argv)
    doc = json.loads(LAYOUT_PATH.read_text())
    shown = panels(doc)
    wanted = {s.topic for p in shown for s in p['series']} - {ERROR_TOPIC}
    msgs = read_bag(args.bag, wanted | set(ERROR_INPUTS))
    if not msgs[topics.REF_DEPTH]:
        sys.exit(f'{args.bag}: no {topics.REF_DEPTH} message')
    t0 = msgs[topics.REF_DEPTH][0][1]
    error = tracking_error(msgs)
    fig = plt.figure(figsize=(11, 9))
    grid = fig.add_gridspec(3, 2, height_ratios=[3, 3, 1.2])
    places = [grid[0, 0], grid[0, 1], grid[1, 0], grid[1, 1], grid[2, :]]
    for panel, place in zip(shown, places):
        ax = fig.add_subplot(place)
        ax.set_title(panel['title'], fontsize=10)
        ax.grid(True, alpha=0.3)
        if panel['kind'] == 'StateTransitions':
            # As the app draws it: a bar per series, one colour per state (its first word).
            end = max(log for m in msgs.values() for log, _, _ in m)
            colors = {}
            for row, s in enumerate(panel['series']):
                changes = [(log, field_value(msg, s.field).split(':')[0])
                           for log, _, msg in msgs[s.topic]]
                for (t, state), (t_next, _) in zip(changes, changes[1:] + [(end, '')]):
                    new = state not in colors
                    color = colors.setdefault(state, f'C{len(colors)}')
                    ax.barh(row, (t_next - t) / 1e9, left=(t - t0) / 1e9, color=color,
                            height=0.5, label=state if new else None)
            ax.set_yticks(range(len(panel['series'])), [s.label for s in panel['series']])
            ax.set_xlabel('t [s] (receive time)')
            ax.legend(fontsize=7, ncol=len(colors), loc='upper left')
            continue
        for s in panel['series']:
            style = {'dashed': '--', 'dotted': ':'}.get(s.style, '-')
            if panel['x'] is not None:  # the user script's XY plot
                ax.plot([e[1] for e in error], [e[2] for e in error], style, color=s.color,
                        lw=0.8, label=s.label)
                continue
            pts = [((stamp - t0) / 1e9, field_value(msg, s.field))
                   for _, stamp, msg in msgs[s.topic]]
            ax.plot([p[0] for p in pts], [p[1] for p in pts], style, color=s.color, lw=1.0,
                    label=s.label)
        ax.legend(fontsize=8)
        ax.set_xlabel('z_err [m]' if panel['x'] else 't [s] (header stamp)')
    fig.suptitle(f'{LAYOUT_PATH.name} on {args.bag} (drawn by scripts/layout_preview.py)',
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(args.out, dpi=100)
    print(f'wrote {args.out}')


if __name__ == '__main__':
    main()
