"""Figures: PNG files of the paper's plots from plain arrays, headless."""
import json
import os
import struct
import subprocess
import sys

import numpy as np
import orient_traj as ot
from orient_traj import plot
import pytest
from scipy.spatial.transform import Rotation

TABLE1_START = 'euler_WUW(0, 0, 0)'
TABLE1_GOAL = 'euler_WUW(0, 2.3562, -pi/2)'
PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'
# matplotlib's tab:red, tab:green, tab:blue: the x', y', z' traces.
TRACE_RGB = ((0.839, 0.153, 0.157), (0.173, 0.627, 0.173), (0.122, 0.467, 0.706))


@pytest.fixture(scope='module')
def lerp():
    return ot.plan(TABLE1_START, TABLE1_GOAL, method='lerp', samples=100)


def png_size(path):
    """Return (width, height) from a PNG's IHDR after checking the signature."""
    with open(path, 'rb') as stream:
        head = stream.read(24)
    assert head[:8] == PNG_SIGNATURE, f'{path} is not a PNG'
    assert head[12:16] == b'IHDR'
    return struct.unpack('>II', head[16:24])


def check_png(path, width, height, min_bytes=15_000):
    assert os.path.isfile(path)
    assert png_size(path) == (width, height)
    assert os.path.getsize(path) > min_bytes


def colour_pixels(path, rgb, tol=0.06):
    from matplotlib.image import imread
    image = imread(path)[..., :3]
    return int(np.count_nonzero((np.abs(image - np.array(rgb)) < tol).all(axis=-1)))


def test_axis_tips_are_the_rotated_axes_as_scipy_rotates_them():
    q = Rotation.random(20, random_state=np.random.default_rng(4)).as_quat()
    tips = plot.axis_tips(q)
    assert tips.shape == (3, 20, 3)
    for k in range(3):
        np.testing.assert_allclose(tips[k], Rotation.from_quat(q).apply(np.eye(3)[k]),
                                   atol=1e-12)


def test_sphere_trace_draws_the_three_axis_traces(tmp_path, lerp):
    path = plot.sphere_trace(lerp.quaternions, str(tmp_path / 'sub' / 'sphere.png'),
                             title='lerp')
    check_png(path, 700, 650)
    blank = plot.sphere_trace(lerp.quaternions[:1], str(tmp_path / 'one.png'))
    for rgb in TRACE_RGB:
        # A trace is a curve of many pixels; one sample is only its start/goal markers.
        assert colour_pixels(path, rgb) > 3 * max(colour_pixels(blank, rgb), 100)


def test_speed_rates_and_frames_figures(tmp_path, lerp):
    check_png(plot.speed_profile(lerp.speed, str(tmp_path / 'v.png')), 800, 450)
    check_png(plot.angular_rates(lerp.t, lerp.angular_velocity, lerp.angular_acceleration,
                                 str(tmp_path / 'w.png'), alpha_note='differenced'), 900, 650)
    check_png(plot.moving_frame(lerp.t, lerp.quaternions, str(tmp_path / 'f.png'),
                                instants=4), 4 * 320, 390)
    # Fewer samples than instants: one panel per sample.
    check_png(plot.moving_frame(lerp.t[:2], lerp.quaternions[:2], str(tmp_path / 'f2.png')),
              2 * 320, 390, min_bytes=5_000)


def test_comparison_figures(tmp_path):
    trajs = [ot.plan(TABLE1_START, TABLE1_GOAL, method=m, samples=40)
             for m in ('lerp', 'slerp', 'squad')]
    names = [t.method for t in trajs]
    path = plot.compare_traces(names, [t.quaternions for t in trajs], [t.speed for t in trajs],
                               str(tmp_path / 'c.png'))
    check_png(path, 3 * 340, 720)
    path = plot.compare_rates(names, [t.t for t in trajs], [t.angular_velocity for t in trajs],
                              str(tmp_path / 'r.png'),
                              angular_accelerations=[t.angular_acceleration for t in trajs])
    check_png(path, 900, int(round(100 * (3.4 * 2 + 0.6))))
    check_png(plot.compare_rates(names, [t.t for t in trajs],
                                 [t.angular_velocity for t in trajs], str(tmp_path / 'r1.png')),
              900, 400, min_bytes=10_000)


@pytest.mark.parametrize('call, match', [
    (lambda p: plot.sphere_trace(np.zeros((5, 3)), p), r'quaternions: .*shape \(5, 3\)'),
    (lambda p: plot.speed_profile([1.0, np.nan], p), 'speed: must be finite'),
    # numpy alone would drop the imaginary part with a warning, or raise its own error.
    (lambda p: plot.speed_profile(np.array([1.0, 1j]), p), 'speed: must be an array of real'),
    (lambda p: plot.sphere_trace([['a', 'b', 'c', 'd']], p), 'quaternions: must be an array'),
    (lambda p: plot.moving_frame([0.0, 1.0], [[0, 0, 0, 1.0]] * 2, p, instants=None),
     'instants: must be a whole number from 1 to 100: None'),
    (lambda p: plot.moving_frame([0.0, 1.0], [[0, 0, 0, 1.0]] * 2, p, instants=2.5),
     'instants: must be a whole number'),
    (lambda p: plot.compare_rates(['a'], [np.arange(4.0)], [np.zeros((3, 3))], p),
     r'ω\[0\]: must have as many rows as times\[0\]: 3 and 4'),
    (lambda p: plot.speed_profile([1.0, 2.0], None) and p, 'path: must be the name of a PNG'),
    (lambda p: plot.angular_rates(np.arange(3.0), np.zeros((3, 3)), np.zeros((2, 3)), p),
     'as many rows'),
    (lambda p: plot.compare_traces(['a', 'b'], [np.eye(4)[:1] + 0], [[1.0]], p),
     'as many names'),
])
def test_bad_arrays_are_refused_by_name(tmp_path, call, match):
    with pytest.raises(ot.OrientationError, match=match):
        call(str(tmp_path / 'x.png'))
    assert not (tmp_path / 'x.png').exists()


def test_importing_plot_series_and_compare_imports_neither_matplotlib_nor_rclpy():
    code = ('import sys, orient_traj.plot, orient_traj.series, orient_traj.compare; '
            "print(sorted(m for m in ('matplotlib', 'rclpy') if m in sys.modules))")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == '[]'


_WITHOUT_MATPLOTLIB = r"""
import contextlib, importlib.abc, io, json, sys


class Refuse(importlib.abc.MetaPathFinder):
    # As an interpreter without matplotlib: its import fails, whatever is installed.
    def find_spec(self, name, path=None, target=None):
        if name.partition('.')[0] == 'matplotlib':
            raise ModuleNotFoundError(f'No module named {name!r}', name=name)
        return None


sys.meta_path.insert(0, Refuse())
from orient_traj.cli import main
results = []
for argv in json.loads(sys.argv[1]):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(argv)
    results.append([status, out.getvalue(), err.getvalue()])
results.append('matplotlib' in sys.modules)
print(json.dumps(results))
"""


def test_without_matplotlib_the_figure_commands_say_what_to_install(tmp_path):
    """plot, compare and demo without matplotlib: one line naming the fix, exit 2, no work."""
    source = tmp_path / 'p.csv'
    source.write_text(ot.plan(TABLE1_START, TABLE1_GOAL, samples=20).to_csv())
    argvs = [['plot', str(source), '-o', str(tmp_path / 'figs')],
             ['compare', '--start', TABLE1_START, '--goal', TABLE1_GOAL, '-o',
              str(tmp_path / 'cmp')],
             ['demo', '-o', str(tmp_path / 'demo')]]
    done = subprocess.run([sys.executable, '-c', _WITHOUT_MATPLOTLIB, json.dumps(argvs)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    *results, imported = json.loads(done.stdout)
    for argv, (status, out, err) in zip(argvs, results):
        assert status == 2 and out == '', (argv, status, out, err)
        assert err == (f'orient-traj {argv[0]}: error: matplotlib is not installed: pip install '
                       'matplotlib (or apt install python3-matplotlib)\n'), err
    assert not imported
    assert sorted(os.listdir(tmp_path)) == ['p.csv']


def test_load_series_takes_a_path_object_and_refuses_what_is_no_path(tmp_path):
    from orient_traj.series import load_series
    plan_file = tmp_path / 'p.csv'
    plan_file.write_text(ot.plan('rpy(0, 0, 0)', 'rpy(0, 0, 1)', samples=5).to_csv())
    assert len(load_series(plan_file).t) == 5
    for value in (str(plan_file).encode(), None, 5, 'a\0b'):
        with pytest.raises(ot.OrientationError) as caught:
            load_series(value)
        assert str(caught.value).startswith('source: must be the path of a plan file, '), \
            str(caught.value)


def test_plot_replaces_a_link_planted_in_the_output_directory_never_writes_through(
        tmp_path, capsys):
    """Each figure is a new file renamed over its name: a link there is replaced, not written."""
    from orient_traj.cli import main

    source = tmp_path / 'p.csv'
    source.write_text(ot.plan(TABLE1_START, TABLE1_GOAL, samples=20).to_csv())
    out = tmp_path / 'figs'
    out.mkdir()
    precious = tmp_path / 'precious.txt'
    precious.write_text('keep me\n')
    dangling = tmp_path / 'nowhere' / 'new.png'
    (out / plot.PLOT_FILES[0]).symlink_to(precious)
    (out / plot.PLOT_FILES[1]).symlink_to(dangling)
    (out / plot.PLOT_FILES[2]).write_bytes(b'old')
    os.chmod(out / plot.PLOT_FILES[2], 0o600)
    umask = os.umask(0o022)
    try:
        status = main(['plot', str(source), '-o', str(out)])
    finally:
        os.umask(umask)
    captured = capsys.readouterr()
    assert status == 0, captured.err
    assert precious.read_text() == 'keep me\n' and not dangling.parent.exists()
    assert sorted(os.listdir(out)) == sorted(plot.PLOT_FILES)
    for name in plot.PLOT_FILES:
        path = out / name
        assert path.is_file() and not path.is_symlink(), name
        assert png_size(path)[0] > 0
        assert os.stat(path).st_mode & 0o777 == 0o644, (name, oct(os.stat(path).st_mode))
    assert captured.out.split() == [str(out / name) for name in plot.PLOT_FILES]
