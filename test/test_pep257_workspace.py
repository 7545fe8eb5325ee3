"""ament_pep257 over the workspace's Python outside the packages: test/, bench/, tools/."""

import os

from ament_pep257.main import main
import pytest

ROOT = os.path.join(os.path.dirname(__file__), '..')


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    rc = main(argv=[os.path.join(ROOT, d) for d in ('test', 'bench', 'tools')])
    # main prints one line per error; pytest shows the captured output on failure.
    assert rc == 0, 'docstring style errors (pep257): see the captured stdout'
