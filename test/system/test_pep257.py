"""Docstrings: ament_pep257, the check `colcon test` runs on a ROS package."""
from pathlib import Path

from ament_pep257.main import main
import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    paths = [str(ROOT / p) for p in ('orient_traj', 'test', 'bench', 'setup.py')]
    assert main(argv=paths) == 0, 'Found code style errors / warnings'
