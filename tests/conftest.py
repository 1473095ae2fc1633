"""Shared fixtures: the nominal models of the shipped arms."""

import pytest

from flexbench.arm import ArmOverrides
from flexbench.nominal import NominalModel


@pytest.fixture(scope="module")
def single():
    """Nominal model of the single link at eps = 0.01."""
    return NominalModel.build("single_link", ArmOverrides(eps=0.01))


@pytest.fixture(scope="module")
def two():
    """Nominal model of the two-link arm."""
    return NominalModel.build("two_link")
