"""ament_flake8 over the package, as ament_python's template runs it (99 columns)."""

import os

from ament_flake8.main import main_with_errors
import pytest

PKG = os.path.join(os.path.dirname(__file__), '..')


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    rc, errors = main_with_errors(argv=[PKG])
    assert rc == 0, f'{len(errors)} code style errors:\n' + '\n'.join(errors)
