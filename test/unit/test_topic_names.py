"""Topic names in the node docstrings and the docs are those of topics.py (they cannot drift)."""

import ast
import fnmatch
import itertools
from pathlib import Path
import re

import pytest

from rov_depth_control import topics

ROOT = Path(__file__).resolve().parents[2]
# The nodes and the plumbing they run on (ros/: the QoS, loops and drivers name topics too).
NODE_MODULES = sorted([*(ROOT / 'rov_depth_control' / 'nodes').glob('*.py'),
                       *(ROOT / 'rov_depth_control' / 'ros').glob('*.py')])
DOCS = [ROOT / 'README.md', *sorted((ROOT / 'docs').glob('*.md'))]

# A name: path characters, '*' patterns and {a,b} groups; a comma outside braces ends it.
NAME = re.compile(r'/rov/(?:[a-z_/*]|\{[a-z_,]*\})+')
GROUP = re.compile(r'\{([a-z_,]*)\}')


def names_in(text: str) -> set:
    """Return the topic names (or patterns) in ``text``, every {a,b} group expanded."""
    found = set()
    for match in NAME.findall(text):
        match = match.rstrip('/')
        parts = GROUP.split(match)  # literal, group, literal, group, ...
        choices = [[p] if i % 2 == 0 else p.split(',') for i, p in enumerate(parts)]
        found.update(''.join(c) for c in itertools.product(*choices))
    return found


def known_topics() -> set:
    """Every topic topics.py names: its string constants and the keys of its tables."""
    known = set()
    for value in vars(topics).values():
        if isinstance(value, str) and value.startswith('/rov/'):
            known.add(value)
        elif isinstance(value, dict):
            known.update(k for k in value if isinstance(k, str) and k.startswith('/rov/'))
    return known


def docstrings(path: Path) -> str:
    """Return every docstring of a module (module, classes, functions), joined."""
    tree = ast.parse(path.read_text(), filename=str(path))
    nodes = [tree, *(n for n in ast.walk(tree) if isinstance(
        n, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)))]
    return '\n'.join(filter(None, (ast.get_docstring(n) for n in nodes)))


def unknown_names(text: str) -> list:
    known = known_topics()
    return sorted(n for n in names_in(text) if n not in known
                  and not ('*' in n and fnmatch.filter(known, n)))


@pytest.mark.parametrize('text, names', [
    ('publishes `/rov/depth`.', {'/rov/depth'}),
    ('subscribes /rov/depth, /rov/velocity and /rov/thrust_applied;',
     {'/rov/depth', '/rov/velocity', '/rov/thrust_applied'}),
    ('`/rov/reference/{depth,velocity,acceleration}`',
     {'/rov/reference/depth', '/rov/reference/velocity', '/rov/reference/acceleration'}),
    ('`/rov/{a,b}/{c,d}`', {'/rov/a/c', '/rov/a/d', '/rov/b/c', '/rov/b/d'}),
    ('the `/rov/reference/*` topics', {'/rov/reference/*'}),
    ('/rov/depth,/rov/thrust: the state', {'/rov/depth', '/rov/thrust'}),
    ('under /rov/controller/.', {'/rov/controller'}),
    ('no topic here: rov/depth, /rovx', set()),
])
def test_extraction(text, names):
    assert names_in(text) == names


@pytest.mark.parametrize('text, unknown', [
    ('`/rov/ref/depth`', ['/rov/ref/depth']),
    ('`/rov/reference/*`', []),
    ('`/rov/refs/*`', ['/rov/refs/*']),
    ('`/rov/reference/{depth,jerk}`', ['/rov/reference/jerk']),
])
def test_drift_is_found(text, unknown):
    assert unknown_names(text) == unknown


@pytest.mark.parametrize('path', NODE_MODULES + DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_topic_named_exists(path):
    text = docstrings(path) if path.suffix == '.py' else path.read_text()
    assert unknown_names(text) == [], f'{path.relative_to(ROOT)} names topics not in topics.py'


def test_the_files_name_topics():
    # The scan is worth something only if it reads the names: the README's topic table.
    assert names_in((ROOT / 'README.md').read_text()) >= set(topics.TOPICS)
