"""Fixtures shared by the test modules under test/."""

import pytest

from dask_harness import dask_cluster


@pytest.fixture(scope='session')
def cluster(tmp_path_factory):
    """One real ``dask scheduler`` and two ``dask worker`` processes for the whole run."""
    with dask_cluster(tmp_path_factory.mktemp('dask')) as c:
        yield c
