"""The Examples of the core's public API run as doctests (they cannot go stale)."""

import doctest
import inspect

import pytest

from rov_depth_control.analysis import world
from rov_depth_control.core import controllers, estimators, law, simulation

# module -> the objects whose docstrings must carry an Examples section
DOCUMENTED = {
    law: [law.FeedbackLinearization, law.make_law],
    estimators: [estimators.make_estimator],
    simulation: [simulation.simulate],
    controllers: [controllers],
    world: [world.world_start],
}


@pytest.mark.parametrize('module', list(DOCUMENTED), ids=lambda m: m.__name__)
def test_examples_pass(module):
    result = doctest.testmod(module, verbose=False, report=True)
    assert result.attempted > 0 and result.failed == 0, f'{result} (the failures are above)'


@pytest.mark.parametrize('obj', [o for objs in DOCUMENTED.values() for o in objs],
                         ids=lambda o: o.__name__)
def test_public_api_has_examples(obj):
    doc = inspect.cleandoc(obj.__doc__)
    assert '\nExamples\n--------\n' in doc and '\n>>> ' in doc
