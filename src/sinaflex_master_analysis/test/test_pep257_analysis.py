"""ament_pep257 over the package (ament convention), as ament_python's template runs it."""

import os

from ament_pep257.main import main
import pytest

PKG = os.path.join(os.path.dirname(__file__), '..')


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    rc = main(argv=[PKG])
    # main prints one line per error; pytest shows the captured output on failure.
    assert rc == 0, 'docstring style errors (pep257): see the captured stdout'
