"""Shared fixtures of the kinematics package's tests."""

import numpy as np
import pytest

from sinaflex_master_kinematics.core.geometry import load_geometry
from sinaflex_master_kinematics.core.kinematics import HandleModel


@pytest.fixture(scope='session')
def geometry():
    """Return the installed default geometry."""
    return load_geometry()


@pytest.fixture(scope='session', params=['right', 'left'])
def model(request, geometry):
    """Each handle of the default geometry in turn."""
    return HandleModel.from_geometry(geometry, request.param)


@pytest.fixture
def rng():
    """Return a seeded generator: failures reproduce."""
    return np.random.default_rng(20261214)
