"""
The README tells the truth: every shell and Python block in it runs.

Blocks fenced ``sh`` and ``python`` are extracted from README.md and executed in a scratch
directory that sees the repository's ``.venv``, ``config`` and ``run``; ``text`` blocks are
for users with a ROS install and are not run here. The parameter table and the metrics
table are checked against the node's declarations and a fresh comparison.
"""
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / 'README.md').read_text(encoding='utf-8')
BLOCKS = re.findall(r'^```(\w+)\n(.*?)^```', README, re.MULTILINE | re.DOTALL)
VENV = Path(sys.prefix)
# What runs this test: executing it from here would recurse.
NOT_HERE = {'./run test'}


def blocks(language):
    return [text for lang, text in BLOCKS if lang == language]


@pytest.fixture
def scratch(tmp_path):
    (tmp_path / '.venv').symlink_to(Path(sys.prefix))
    (tmp_path / 'config').symlink_to(ROOT / 'config')
    (tmp_path / 'run').symlink_to(ROOT / 'run')
    return tmp_path


def _script(text):
    lines = [line.split('#')[0].rstrip() if line.startswith('./run') else line
             for line in text.splitlines()]
    return '\n'.join(line for line in lines if line.strip() not in NOT_HERE)


def test_readme_has_the_two_quick_start_commands_first():
    first = blocks('sh')[0]
    assert [line.split('#')[0].strip() for line in first.splitlines()] == \
        ['./run demo', './run test']
    ci = (ROOT / '.ci' / 'run').read_text(encoding='utf-8')
    assert 'exec ./run test' in ci


def _run_block(scratch, index):
    script = _script(blocks('sh')[index])
    result = subprocess.run(['bash', '-e', '-c', script], cwd=scratch, capture_output=True,
                            text=True, timeout=240, env=dict(os.environ, PYTHONUNBUFFERED='1'))
    assert result.returncode == 0, f'{script}\n--- stdout\n{result.stdout}\n--- stderr\n' \
        f'{result.stderr}'
    assert 'Traceback' not in result.stderr
    return result


@pytest.mark.parametrize('index', range(1, len(blocks('sh'))))
def test_shell_block_runs(scratch, index):
    _run_block(scratch, index)


def test_quick_start_demo_makes_what_it_says(scratch):
    """``./run demo``: a bag per method, figures read back from each, the table."""
    import orient_traj as ot
    from orient_traj.compare import METRIC_COLUMNS
    result = _run_block(scratch, 0)
    out = scratch / 'demo_out'
    assert 'demo_out' in result.stdout and 'replay: sent' in result.stdout
    bags = sorted((out / 'bags').iterdir())
    assert len(bags) == len(ot.METHODS)
    for bag in bags:
        assert (bag / 'metadata.yaml').stat().st_size > 500
        assert (bag / f'{bag.name}_0.mcap').stat().st_size > 10_000
    for method in ot.METHODS:
        pngs = sorted((out / 'figures' / method).glob('*.png'))
        assert [p.name for p in pngs] == ['frames.png', 'rates.png', 'speed.png', 'sphere.png']
        assert all(p.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and p.stat().st_size > 10_000
                   for p in pngs)
        info = (out / 'info' / f'{method}.txt').read_text(encoding='utf-8')
        assert 'Count: 101' in info and re.search(rf'method +: {method}\n', info)
    rows = (out / 'compare' / 'metrics.csv').read_text(encoding='utf-8').splitlines()
    assert rows[0] == ','.join(METRIC_COLUMNS)
    assert [row.split(',')[0] for row in rows[1:]] == list(ot.METHODS)
    spread = {row.split(',')[0]: float(row.split(',')[2]) for row in rows[1:]}
    assert spread['slerp'] == pytest.approx(1.0, abs=1e-9) and spread['lerp'] > 1.2


@pytest.fixture
def running_node(scratch):
    node = subprocess.Popen([str(VENV / 'bin' / 'orient_traj_node')], cwd=scratch,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    time.sleep(1.0)
    yield node
    node.send_signal(signal.SIGINT)
    out, _ = node.communicate(timeout=10)
    assert node.returncode == 0, out


@pytest.mark.parametrize('index', range(len(blocks('python'))))
def test_python_block_runs(scratch, running_node, index):
    result = subprocess.run([sys.executable, '-c', blocks('python')[index]], cwd=scratch,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


def test_yaml_block_is_a_params_file_the_node_accepts(scratch):
    (params,) = blocks('yaml')
    assert yaml.safe_load(params)['orient_traj']['ros__parameters']['waypoints']
    (scratch / 'params.yaml').write_text(params, encoding='utf-8')
    node = subprocess.Popen([str(VENV / 'bin' / 'orient_traj_node'), '--ros-args',
                             '--params-file', 'params.yaml'], cwd=scratch,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    time.sleep(2.0)
    assert node.poll() is None, node.communicate()[0]
    node.send_signal(signal.SIGINT)
    out, _ = node.communicate(timeout=10)
    assert node.returncode == 0 and 'squad/quintic' in out, out


def test_parameter_table_matches_the_node():
    from orient_traj.ros import parameters
    rows = re.findall(r'^\| `(\w+)` \| (string\[\]|string|double|bool) \| `(.*?)` \|',
                      README, re.MULTILINE)
    assert [name for name, *_ in rows] == list(parameters.NAMES)
    words = {'string': str, 'double': float, 'bool': bool, 'string[]': list}
    for name, kind, shown in rows:
        value = parameters.SPECS[name][0]
        assert isinstance(value, words[kind]), name
        assert shown == _as_written(value), name


def _as_written(value):
    if isinstance(value, bool):
        return str(value).lower()
    if value in ('', []):
        return repr(value)
    return str(value)


def test_metrics_table_is_what_compare_measures(tmp_path):
    from orient_traj import compare
    table = re.search(r'^\| method \| path_angle .*?(?=\n\n)', README,
                      re.MULTILINE | re.DOTALL).group(0)
    header, _, *lines = [[cell.strip() for cell in line.strip('|').split('|')]
                         for line in table.splitlines()]
    # Every metric compare measures, in its order, each checked by its name.
    assert header[1:] == list(compare.METRIC_COLUMNS[1:]), header
    made = compare.compare_case('euler_WUW(0, 0, 0)', 'euler_WUW(0, 2.3562, -pi/2)',
                                tmp_path, duration=2.0, rate=50.0)
    measured = {row['method']: row for row in made['rows']}
    for method, *cells in lines:
        row = measured[method]
        for column, cell in zip(header[1:], cells):
            assert float(cell) == pytest.approx(row[column], rel=1e-5, abs=1e-12), \
                (method, column)
