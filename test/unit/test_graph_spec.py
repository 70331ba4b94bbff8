"""
The graph declared once (rov_depth_control/graph.py) is what the docs, sil and the launch say.

Each node's docstring table names the topics the spec gives it; ``rov-depth
sil``'s waits and the launch file's are the spec's counts; every topic
constant is a row of the one topic table.
"""

import ast
import itertools
from pathlib import Path
import re

from rov_depth_control import graph, topics
from rov_depth_control.sil.case import CaseRun
from rov_depth_control.sil.config import prepare
from rov_depth_control.sil.graph import NODES as SIL_NODES, PUBLISHES
from rov_depth_control.sil.probe import WATCHED
from test_launch import stubbed_description  # noqa: F401 (a fixture)
from test_topic_names import names_in

ROOT = Path(__file__).resolve().parents[2]
ROW = re.compile(r'^(\w+)\s{2,}(.*)$')


def table_rows(module: str) -> dict:
    """Return row name -> text of the table in a node module's docstring."""
    path = ROOT / 'rov_depth_control' / 'nodes' / f'{module}.py'
    doc = ast.get_docstring(ast.parse(path.read_text()))
    body = doc.split('=====')[1:-1]  # between the table's rules
    rows, key = {}, None
    for line in '\n'.join(body).splitlines():
        m = ROW.match(line)
        if m:
            key = m.group(1)
            rows[key] = m.group(2)
        elif key and line.strip() and not line.lstrip().startswith('='):
            rows[key] += ' ' + line.strip()
    return rows


def topics_in(text: str) -> set:
    return names_in(text) | ({topics.CLOCK} if re.search(r'(?<![\w/])/clock\b', text) else set())


def test_each_node_table_names_the_topics_of_its_spec():
    for name in ('plant', 'controller', 'estimator', 'trajectory'):
        rows = table_rows(name)
        subscribed, published = graph.every_topic(name)
        assert topics_in(rows['subscribes']) == subscribed, name
        assert topics_in(rows['publishes']) == published, name


def test_every_endpoint_is_a_topic_of_the_table_and_the_recorder_takes_every_one():
    for name, spec in graph.NODES.items():
        for e in spec.subscribes + spec.publishes:
            assert e.topic in topics.BY_NAME, (name, e)
    published = {e.topic for s in graph.NODES.values() for e in s.publishes}
    assert published - {topics.CLOCK} == set(graph.subscriptions('recorder'))
    # Every constant of topics.py names a row of the table.
    names = {v for k, v in vars(topics).items() if k.isupper() and isinstance(v, str)
             and v.startswith('/')}
    assert names == set(topics.BY_NAME)
    # sil sees every publication that both modes have.
    assert set(SIL_NODES) == set(graph.NODES)
    assert PUBLISHES['plant'] == graph.publications('plant')  # /clock: lockstep only


def test_each_own_parameter_has_a_range_its_default_is_in():
    for name, spec in graph.NODES.items():
        names = [p.spec.name for p in spec.parameters]
        assert len(names) == len(set(names)) and not set(names) & spec.declared, name
        for p in spec.parameters:
            if p.spec.type == 'bool':
                assert isinstance(p.default, bool), (name, p)
                continue
            assert p.spec.type in ('int', 'float') and p.spec.high is not None, (name, p)
            assert p.spec.low <= p.default <= p.spec.high, (name, p)
            assert not (p.spec.low_open and p.default == p.spec.low), (name, p)


def test_sil_waits_are_the_spec_counts(tmp_path):
    for lockstep in (False, True):
        cfg = prepare(tmp_path / f'sil{lockstep}', ['none'], lockstep=lockstep)
        run = CaseRun(cfg, 'none', 0)
        mode = graph.LOCKSTEP if lockstep else graph.REAL_TIME
        for i, name in enumerate(SIL_NODES):
            over = run.overrides(name)
            for param, wait in graph.NODES[name].waits.items():
                if mode not in wait.modes:
                    assert param not in over
                    continue
                # The nodes started before it, and the probe where it watches the topic.
                want = min(sum(t in graph.subscriptions(n) for n in SIL_NODES[:i])
                           + (t in WATCHED) for t in wait.topics)
                assert over[param] == want, (name, param, lockstep)


def test_the_launch_waits_are_the_spec_counts(stubbed_description):  # noqa: F811
    desc, c = stubbed_description
    (group,) = [e for e in desc.args[0] if isinstance(e, c['GroupAction'])]
    (traj,) = [n for n in group.args[0] if isinstance(n, c['Node'])
               and n.kwargs['executable'] == 'trajectory']
    waits = traj.kwargs['parameters'][-1]
    assert set(waits) == set(graph.NODES['trajectory'].waits)
    for param, value in waits.items():
        for use_plant, live in itertools.product(('true', 'false'), repeat=2):
            running = [n for n in graph.NODES if use_plant == 'true' or n != 'plant']
            config = {'use_plant': use_plant, 'live': live}
            if isinstance(value, c['PythonExpression']):
                text = ''.join(config[p.args[0]] if isinstance(p, c['LaunchConfiguration'])
                               else p for p in value.args[0])
                value_here = eval(text)  # noqa: S307 (the launch file's own expression)
            else:
                value_here = value
            # The live node subscribes to every topic: one more subscriber to wait for.
            assert value_here == graph.subscriber_wait('trajectory', param, running) + (
                live == 'true')
