"""Typing: mypy finds no error in the pure-numpy core and the bag layer (see mypy.ini)."""
from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[2]


def test_mypy_core_and_bag():
    result = subprocess.run([sys.executable, '-m', 'mypy', '--config-file',
                             str(ROOT / 'mypy.ini')], cwd=ROOT, capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
