"""Typing: mypy on the pure-numpy core finds no error (issue 5; configuration in mypy.ini)."""
from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parent.parent


def test_mypy_core():
    result = subprocess.run([sys.executable, '-m', 'mypy', '--config-file',
                             str(ROOT / 'mypy.ini')], cwd=ROOT, capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
