"""
The Foxglove layout of Figure 3, built with the Foxglove SDK's layout types.

The shipped file is in the form the app's *Layouts* > *Import from file* reads
(what its *Export* writes: ``configById``, a ``layout`` tree of splits,
``userNodes``): :func:`app_layout` converts the SDK's layout to it, the panels'
configurations unchanged.

Figure 3's four panels (z and z_d; u and the applied thrust; d and d_hat; the
tracking error's phase portrait) and a state-transitions panel of the
controller's and the plant's status, on a bag and on a live connection alike:
every series is plotted against its header stamp, the sample's time in either.
The phase portrait needs z - z_d and its rate, which no topic carries: a user
script of the layout computes them (:data:`ERROR_TOPIC`), in the browser.

``python -m rov_depth_control.live.layout`` prints the layout;
``rov_depth_control/data/foxglove_layout.json`` is that output
(test/unit/test_live_layout.py checks that it is, and its topics).
"""

from __future__ import annotations

import json
import sys
from typing import List, NamedTuple, Optional, Tuple

from .. import topics

# The user script's output: the prefix older versions of the app require of it.
ERROR_TOPIC = '/studio_script/tracking_error'
ERROR_INPUTS = (topics.DEPTH, topics.VELOCITY, topics.REF_DEPTH, topics.REF_VELOCITY)

# TypeScript, run by Foxglove on each input message in receive-time order; it emits the
# error at each depth sample against the newest reference, as analysis/table1.py's
# z_err = z - z_d and z_err_dot = z_dot - z_dot_d.
_SCRIPT = """\
import { Input } from "./types.ts";

type Output = { z_err: number; z_err_dot: number };

export const inputs = %(inputs)s;
export const output = "%(output)s";

let zDot: number | undefined;
let zD: number | undefined;
let zDotD: number | undefined;

export default function script(
  event: %(events)s,
): Output | undefined {
  switch (event.topic) {
    case "%(velocity)s":
      zDot = event.message.twist.linear.z;
      return undefined;
    case "%(ref_depth)s":
      zD = event.message.point.z;
      return undefined;
    case "%(ref_velocity)s":
      zDotD = event.message.twist.linear.z;
      return undefined;
    case "%(depth)s":
      if (zD === undefined || zDot === undefined || zDotD === undefined) {
        return undefined;
      }
      return { z_err: event.message.point.z - zD, z_err_dot: zDot - zDotD };
  }
  return undefined;
}
"""


def script_source() -> str:
    """Return the user script that computes the tracking error and its rate."""
    return _SCRIPT % {
        'inputs': json.dumps(list(ERROR_INPUTS)), 'output': ERROR_TOPIC,
        'events': ' | '.join(f'Input<"{t}">' for t in ERROR_INPUTS),
        'depth': topics.DEPTH, 'velocity': topics.VELOCITY, 'ref_depth': topics.REF_DEPTH,
        'ref_velocity': topics.REF_VELOCITY}


def _value(topic: str) -> str:
    """Return the FoxQL path of a stamped topic's value (``/rov/depth.point.z``)."""
    field = topics.BY_NAME[topic].field
    # The value fields of topics.py name the message's fields below the stamped type.
    return f'{topic}.{field}'


def build():
    """Return the layout (a ``foxglove.layouts.Layout``)."""
    import foxglove.layouts as fl

    def series(topic: str, label: str, color: str, style: str = 'solid'):
        return fl.PlotSeries(value=_value(topic), label=label, color=color, enabled=True,
                             timestamp_method='headerStamp', line_style=style)

    def plot(title: str, y_label: str, *paths):
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=list(paths), show_legend=True, legend_display='floating',
            is_synced=True, x_axis_val='timestamp', x_axis_label='t [s]',
            y_axis_label=y_label, x_axis_display_method='relative'))

    depth = plot('(a) depth', 'z [m] (down)',
                 series(topics.DEPTH, 'z', '#1f77b4'),
                 series(topics.REF_DEPTH, 'z_d', '#000000', 'dashed'))
    thrust = plot('(b) control signal', 'u [N]',
                  series(topics.THRUST, 'u (commanded)', '#d62728'),
                  series(topics.THRUST_APPLIED, 'thrust applied', '#ff7f0e', 'dashed'))
    disturbance = plot('(c) disturbance and estimate', 'force [N]',
                       series(topics.DISTURBANCE, 'd', '#000000'),
                       series(topics.DISTURBANCE_ESTIMATE, 'd_hat', '#2ca02c'))
    phase = fl.PlotPanel(title='(d) phase portrait of the tracking error', config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f'{ERROR_TOPIC}.z_err_dot', label='z_err_dot vs z_err',
                             color='#9467bd', enabled=True)],
        x_axis_val='custom',
        x_axis_path=fl.PlotXAxisPath(value=f'{ERROR_TOPIC}.z_err', enabled=True),
        time_range='all', x_axis_label='z_err [m]', y_axis_label='z_err_dot [m/s]',
        show_legend=False))
    status = fl.StateTransitionsPanel(title='status', config=fl.StateTransitionsConfig(
        paths=[fl.StateTransitionsSeries(value=f'{topics.CONTROLLER_STATUS}.data',
                                         label='controller', enabled=True,
                                         timestamp_method='receiveTime'),
               fl.StateTransitionsSeries(value=f'{topics.PLANT_STATUS}.data',
                                         label='plant', enabled=True,
                                         timestamp_method='receiveTime')],
        is_synced=True, show_legend=True))

    def row(*panels):
        return fl.SplitContainer(direction='row',
                                 items=[fl.SplitItem(content=p) for p in panels])

    grid = fl.SplitContainer(direction='column', items=[
        fl.SplitItem(proportion=3, content=row(depth, thrust)),
        fl.SplitItem(proportion=3, content=row(disturbance, phase)),
        fl.SplitItem(proportion=1, content=status)])
    return fl.Layout(content=grid, user_scripts={
        'tracking_error': fl.UserScript(name='tracking error (Figure 3 d)',
                                        source_code=script_source())})


def app_layout(sdk: dict) -> dict:
    """
    Return the app's layout file of an SDK layout (``Layout.to_json()``, parsed).

    Each panel becomes ``configById['<type>!<n>']`` (its title as
    ``foxglovePanelTitle``); each split of n items a chain of binary splits with
    their ``splitPercentage``; the user scripts ``userNodes``.
    """
    config_by_id = {}

    def tree(node):
        if node['type'] == 'panel':
            panel_id = f"{node['panelType']}!{len(config_by_id) + 1}"
            config_by_id[panel_id] = dict(node.get('config') or {})
            if node.get('title'):
                config_by_id[panel_id]['foxglovePanelTitle'] = node['title']
            return panel_id
        if node['type'] != 'split':
            raise ValueError(f"no app form for a {node['type']!r} container")
        items = node['items']
        first = tree(items[0]['content'])
        if len(items) == 1:
            return first
        rest = {'type': 'split', 'direction': node['direction'], 'items': items[1:]}
        share = items[0]['proportion'] / sum(i['proportion'] for i in items)
        return {'first': first, 'second': tree(rest), 'direction': node['direction'],
                'splitPercentage': round(100 * share, 3)}

    layout = tree(sdk['content'])
    return {'configById': config_by_id, 'globalVariables': sdk.get('variables') or {},
            'userNodes': sdk.get('userScripts') or {}, 'playbackConfig': {'speed': 1},
            'layout': layout}


class Series(NamedTuple):
    """A curve of a panel of the app's layout file: a topic's field, its label and style."""

    label: str
    topic: str
    field: str  # e.g. 'point.z'; 'data' of a status
    color: Optional[str]
    style: Optional[str]


def split_path(path: str) -> Tuple[str, str]:
    """Return (topic, field) of a message path: ``/rov/depth.point.z`` -> the two."""
    topic, _, field = path.partition('.')
    return topic, field


def panels(doc: dict) -> List[dict]:
    """
    Return the panels of an app layout file, in the tree's order.

    Each: ``id``, ``kind`` (Plot, StateTransitions), ``title``, ``series``
    (:class:`Series`) and ``x`` (topic, field) of an XY plot or None.
    """
    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node['first']) + leaves(
            node['second'])

    out = []
    for panel_id in leaves(doc['layout']):
        cfg = doc['configById'][panel_id]
        series = [Series(p.get('label') or p['value'], *split_path(p['value']),
                         p.get('color'), p.get('lineStyle')) for p in cfg.get('paths', [])]
        x = cfg.get('xAxisPath') if cfg.get('xAxisVal') == 'custom' else None
        out.append({'id': panel_id, 'kind': panel_id.split('!')[0],
                    'title': cfg.get('foxglovePanelTitle', panel_id), 'series': series,
                    'x': split_path(x['value']) if x else None})
    return out


def field_value(message, field: str):
    """Return a decoded message's field by its dotted path (``point.z``)."""
    for name in field.split('.'):
        message = getattr(message, name)
    return message


def layout_json() -> str:
    """Return the layout as the shipped file holds it (the app's form, indented)."""
    return json.dumps(app_layout(json.loads(build().to_json())), indent=2) + '\n'


if __name__ == '__main__':
    sys.stdout.write(layout_json())
