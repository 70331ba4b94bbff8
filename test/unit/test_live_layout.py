"""
The Foxglove layout shipped with the package, and what the live node advertises.

The layout's topic names are those of topics.py (a renamed topic would leave a
panel empty without a word); the shipped file is what live/layout.py builds;
the live channels carry the bags' schemas; ``--live`` addresses.
"""

import json
from pathlib import Path
import re

import pytest

from rov_depth_control import live, topics
from rov_depth_control.bag.definitions import message_definition
from rov_depth_control.live import layout

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / 'rov_depth_control' / 'data' / 'foxglove_layout.json'


def _paths(node, key=None):
    """Yield every FoxQL path of the layout: each ``value`` string of a panel's config."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, k)
    elif isinstance(node, list):
        for v in node:
            yield from _paths(v, key)
    elif key == 'value' and isinstance(node, str):
        yield node


def _topic(path):
    """Return the topic of a FoxQL path: ``/rov/depth.point.z`` -> ``/rov/depth``."""
    return re.match(r'(/[\w/]+)', path).group(1)


def _field_exists(type_name, field):
    """Whether ``field`` (``point.z``) is a field path of the ROS type's definition."""
    _, text = message_definition(type_name)
    sections = {'': text.split('=' * 80)[0]}
    for part in text.split('=' * 80)[1:]:
        head, _, body = part.strip().partition('\n')
        sections[head.replace('MSG: ', '').split('/')[-1]] = body
    fields = sections['']
    for name in field.split('.'):
        match = re.search(rf'^\s*([\w/]+)\s+{name}\b', fields, re.M)
        if match is None:
            return False
        fields = sections.get(match.group(1).split('/')[-1], '')
    return True


def test_the_shipped_layout_is_the_built_one():
    assert SHIPPED.read_text() == layout.layout_json(), (
        'regenerate: python -m rov_depth_control.live.layout > ' + str(SHIPPED.relative_to(ROOT)))
    assert live.LAYOUT_PATH == SHIPPED


def test_every_topic_of_the_layout_is_in_topics_py():
    doc = json.loads(SHIPPED.read_text())
    (script,) = doc['userNodes'].values()
    source = script['sourceCode']
    inputs = json.loads(re.search(r'export const inputs = (\[.*\]);', source).group(1))
    output = re.search(r'export const output = "(.*)";', source).group(1)
    assert output == layout.ERROR_TOPIC and output.startswith('/studio_script/')
    assert set(inputs) <= set(topics.BY_NAME)
    # The script reads each input's value field as topics.py names it.
    for topic in inputs:
        assert f'event.message.{topics.BY_NAME[topic].field}' in source, topic
    used = {_topic(p) for p in _paths(doc['configById'])}
    assert used - {output} <= set(topics.BY_NAME), used - set(topics.BY_NAME)
    # Figure 3's four panels and the status: the topics it needs are all there.
    assert used >= {topics.DEPTH, topics.REF_DEPTH, topics.THRUST, topics.THRUST_APPLIED,
                    topics.DISTURBANCE, topics.DISTURBANCE_ESTIMATE, topics.CONTROLLER_STATUS,
                    output}
    for path in _paths(doc['configById']):
        topic = _topic(path)
        if topic != output:
            field = path[len(topic) + 1:]
            assert _field_exists(topics.BY_NAME[topic].type_name, field), path


def test_field_check_refuses_a_wrong_field():
    assert _field_exists('geometry_msgs/msg/WrenchStamped', 'wrench.force.z')
    assert not _field_exists('geometry_msgs/msg/WrenchStamped', 'wrench.torque.w')
    assert not _field_exists('geometry_msgs/msg/PointStamped', 'pose.z')


def test_the_layout_is_installed():
    text = (ROOT / 'setup.py').read_text()
    assert "'rov_depth_control/data/foxglove_layout.json'" in text
    assert "'share/' + package_name + '/layouts'" in text


def test_live_channels_carry_the_bags_schemas():
    specs = live.channels()
    assert [s.topic for s in specs] == list(topics.RECORDED_TOPICS)
    for spec in specs:
        assert spec.schema_name == topics.RECORDED_TOPICS[spec.topic]
        assert (spec.schema_encoding, spec.schema) == message_definition(spec.schema_name)
        assert spec.schema_encoding == live.SCHEMA_ENCODING and spec.schema


@pytest.mark.parametrize('text, address', [
    ('127.0.0.1:8765', ('127.0.0.1', 8765)),
    ('0.0.0.0:9000', ('0.0.0.0', 9000)),
    (':9001', ('127.0.0.1', 9001)),
    ('localhost', ('localhost', 8765)),
    ('[::1]:8766', ('::1', 8766)),
])
def test_live_addresses(text, address):
    assert live.parse_address(text) == address


@pytest.mark.parametrize('text', ['host:port', '127.0.0.1:70000', '1.2.3.4:-1'])
def test_bad_live_addresses(text):
    with pytest.raises(ValueError, match='HOST:PORT'):
        live.parse_address(text)


def _leaves(node):
    return [node] if isinstance(node, str) else _leaves(node['first']) + _leaves(node['second'])


def test_the_layout_is_in_the_apps_form():
    doc = json.loads(SHIPPED.read_text())
    assert set(doc) == {'configById', 'globalVariables', 'userNodes', 'playbackConfig', 'layout'}
    # Every panel of the tree is configured, and every configured panel is in the tree.
    assert sorted(_leaves(doc['layout'])) == sorted(doc['configById'])
    kinds = sorted(panel.split('!')[0] for panel in doc['configById'])
    assert kinds == ['Plot'] * 4 + ['StateTransitions']
    titles = {c['foxglovePanelTitle'] for c in doc['configById'].values()}
    assert {'(a) depth', '(d) phase portrait of the tracking error', 'status'} <= titles
    # The phase portrait: the error's rate against the error (an XY plot).
    (phase,) = [c for c in doc['configById'].values() if c.get('xAxisVal') == 'custom']
    assert phase['xAxisPath']['value'] == layout.ERROR_TOPIC + '.z_err'


def test_a_split_of_three_is_a_chain_of_two():
    panel = {'type': 'panel', 'panelType': 'Plot', 'config': {}}
    sdk = {'content': {'type': 'split', 'direction': 'column', 'items': [
        {'proportion': 2, 'content': panel}, {'proportion': 1, 'content': panel},
        {'proportion': 1, 'content': panel}]}}
    tree = layout.app_layout(sdk)['layout']
    assert tree == {'first': 'Plot!1', 'direction': 'column', 'splitPercentage': 50.0,
                    'second': {'first': 'Plot!2', 'second': 'Plot!3', 'direction': 'column',
                               'splitPercentage': 50.0}}
