"""Each law and estimator reads exactly the scenario names it declares, which the nodes declare."""

from __future__ import annotations

import pytest

from rov_depth_control.core import estimators, law
from rov_depth_control.core.params import load_scenario


class Strict(dict):
    """A scenario that records which names are read."""

    def __init__(self, values):
        super().__init__(values)
        self.read = set()

    def __getitem__(self, name):
        self.read.add(name)
        return super().__getitem__(name)


@pytest.mark.parametrize('name', sorted(law.LAWS))
def test_a_law_reads_exactly_its_parameters(name):
    values = Strict(dict(load_scenario(), law=name))
    law.make_law(values)
    assert values.read - {'law'} == set(law.LAWS[name].PARAMETERS)


@pytest.mark.parametrize('kind', sorted(estimators.ESTIMATORS))
def test_an_estimator_reads_exactly_its_parameters(kind):
    values = Strict(load_scenario())
    estimators.make_estimator(kind, values)
    assert values.read == set(estimators.parameters(kind))


def test_the_module_lists_are_the_union():
    assert set(law.PARAMETERS) == {n for c in law.LAWS.values() for n in c.PARAMETERS}
    assert set(estimators.PARAMETERS) == {n for k in estimators.ESTIMATORS
                                          for n in estimators.parameters(k)}
