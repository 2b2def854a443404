"""Bad input through every entry point: library, CLI, launch, set_parameters, ~/plan."""
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
import functools
import math
import os
import pathlib
import re
import subprocess
import sys
import threading
import time
import tracemalloc
import warnings

from geometry_msgs.msg import QuaternionStamped
from nav_msgs.srv import GetPlan
import numpy as np
import orient_traj as ot
from orient_traj.ros.node import OrientTrajNode
import pytest
from rcl_interfaces.msg import Log
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from scipy.spatial.transform import Rotation
from std_srvs.srv import Trigger
from support import (
    InProcess, parameter_request, rclpy_session, run_cli_batch, wait as support_wait)
import yaml

BIN = pathlib.Path(sys.executable).parent
CLI = str(BIN / 'orient-traj')
NODE = str(BIN / 'orient_traj_node')
NAMESPACE = '/bad_input'
START = 'quaternion(0, 0, 0, 1)'
GOAL = 'euler_WUW(0, 2.3562, -pi/2)'
# The node's goal, independently: the paper's Table 1 goal, intrinsic z-x-z.
GOAL_Q = Rotation.from_euler('ZXZ', [0.0, 2.3562, -np.pi / 2]).as_quat()
STREAM_RATE = 200.0
STREAM_DURATION = 0.1
STREAM_SAMPLES = 21
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
PAPER_MATRIX = 'matrix(0, 1, 0, 0.7071, 1, -0.7071, -0.7071, 0, -0.7071)'
MiB = 1024 * 1024
# A plan or child process that allocated its samples would be far above these.
LIB_PEAK_BYTES = 1 * MiB
CHILD_RSS_BYTES = 400 * MiB

ARITH = r'arithmetic over numbers and pi'
FINITE = r'values must be finite numbers'
POSITIVE = r'must be a finite number > 0'
# The descriptors' ranges, as the node says them at launch and as rclpy says them at run time.
RANGE = r'must be within \[0, |out of range'
ORIENTATION_PARAMS = ('start', 'goal')
NODE_PARAMS = ('start', 'goal', 'waypoints', 'method', 'profile', 'duration', 'rate',
               'frame_id', 'mode', 'autostart', 'euler_seq', 'max_velocity')
CLI_OPTIONS = {'start': '--start', 'goal': '--goal', 'method': '--method',
               'profile': '--profile', 'samples': '--samples', 'duration': '--duration',
               'rate': '--rate', 'euler_seq': '--euler-seq', 'max_velocity': '--max-velocity'}


@dataclass
class Case:
    """One bad input, what every entry point must say about it, and where it applies."""

    label: str
    inputs: dict
    name: str
    rule: str
    shown: str
    # entry point -> {'name'/'rule'/'shown': what it says instead, 'xfail': a known bug}
    per_entry: dict = field(default_factory=dict)
    only: tuple = None

    def entries(self):
        """Return the entry points this input reaches."""
        if self.only is not None:
            return self.only
        names = set(self.inputs)
        found = []
        if names <= {'start', 'goal', 'waypoints', 'method', 'profile', 'samples', 'duration',
                     'rate', 'euler_seq', 'max_velocity'}:
            found.append('lib')
            waypoints = self.inputs.get('waypoints', [])
            if isinstance(waypoints, list) and all(isinstance(w, str) for w in waypoints) \
                    and all(isinstance(v, (str, float, int, list)) for v in self.inputs.values()):
                found.append('cli')
        if len(names) == 1 and names <= set(ORIENTATION_PARAMS):
            found.append('convert')
        if names <= set(NODE_PARAMS):
            found += ['launch', 'set_parameters']
        return tuple(found)

    def expect(self, entry):
        """Return (name, rule, shown, xfail reason or None) at `entry`."""
        over = self.per_entry.get(entry, {})
        name = over.get('name', 'orientation' if entry == 'convert' else self.name)
        return name, over.get('rule', self.rule), over.get('shown', self.shown), \
            over.get('xfail')


def orientation(id_, text, rule, shown, param='goal', **per_entry):
    return Case(id_, {param: text}, param, rule, shown, per_entry)


def parameter(id_, inputs, name, rule, shown, only=None, **per_entry):
    return Case(id_, inputs, name, rule, shown, per_entry, only)


class Endless:
    """A waypoint list claiming a billion entries: refused by its length, never read."""

    def __len__(self):
        return 10 ** 9

    def __getitem__(self, i):
        raise AssertionError('waypoints were read before their count was checked')


NESTED = '(' * 40 + '1' + ')' * 40
LONG = 'rpy(' + '+'.join('1' * 1500) + ', 0, 0)'
CASES = [
    # -- wrong arity, words, empty, broken syntax
    orientation('empty', '', 'must be written kind', "''"),
    orientation('blank', '   ', 'must be written kind', "'   '"),
    orientation('no_values', 'rpy()', 'rpy takes 3 values', 'got 0'),
    orientation('two_for_rpy', 'rpy(1, 2)', 'rpy takes 3 values', 'got 2'),
    orientation('four_for_rpy', 'rpy(0, 0, 0, 0)', 'rpy takes 3 values', 'got 4',
                param='start'),
    orientation('five_for_quaternion', 'quaternion(0, 0, 0, 1, 0)', 'quaternion takes 4 values',
                'got 5'),
    orientation('eight_for_matrix', 'matrix(1, 0, 0, 0, 1, 0, 0, 0)',
                'matrix takes 9 or 16 values', 'got 8'),
    orientation('two_for_euler', 'euler_ZXZ(0, 3*pi/4)', 'euler_ZXZ takes 3 values', 'got 2'),
    orientation('words', 'rpy(a, b, c)', ARITH, "unknown name 'a'"),
    orientation('empty_value', 'rpy(1, , 2)', ARITH, 'empty value'),
    orientation('unclosed', 'rpy(1, 2, 3', 'must be written kind', "'rpy(1, 2, 3'"),
    orientation('trailing_text', 'rpy(1, 2, 3) and more', 'must be written kind',
                "'rpy(1, 2, 3) and more'"),
    # -- NaN, inf, overflow
    orientation('nan_word', 'rpy(nan, 0, 0)', ARITH, "unknown name 'nan'"),
    orientation('inf_word', 'quaternion(inf, 0, 0, 1)', ARITH, "unknown name 'inf'"),
    orientation('overflow_literal', 'rpy(1e999, 0, 0)', FINITE, 'inf'),
    orientation('overflow_product', 'rpy(0, 1e308*10, 0)', FINITE, 'inf'),
    orientation('overflow_degrees', 'rpy_deg(0, 0, 1e400)', FINITE, 'inf'),
    orientation('division_by_zero', 'rpy(1/0, 0, 0)', ARITH, 'division by zero'),
    # -- unknown kinds and sequences, _deg where there are no angles
    orientation('unknown_kind', 'quat(0, 0, 0, 1)', 'unknown kind', "'quat'"),
    orientation('repeated_axis', 'euler_XXY(0, 0, 0)', 'unknown Euler sequence', "'XXY'"),
    orientation('mixed_case_sequence', 'euler_XyZ(0, 0, 0)', 'unknown Euler sequence',
                "'XyZ'"),
    orientation('four_letter_sequence', 'euler_XYZW(0, 0, 0)', 'unknown kind', "'euler_XYZW'"),
    orientation('quaternion_deg', 'quaternion_deg(0, 0, 0, 1)', 'no _deg form',
                "'quaternion_deg'"),
    orientation('matrix_deg', 'matrix_deg(1, 0, 0, 0, 1, 0, 0, 0, 1)', 'no _deg form',
                "'matrix_deg'"),
    # -- the kind: [..] form and its mistakes
    orientation('list_form_arity', 'quaternion: [0, 0, 0]', 'quaternion takes 4 values',
                'got 3'),
    orientation('list_form_unclosed', 'quaternion: [0, 0, 0, 1', 'must be written kind',
                "'quaternion: [0, 0, 0, 1'"),
    orientation('list_form_parentheses', 'rpy: (0, 0, 1)', 'must be written kind',
                "'rpy: (0, 0, 1)'"),
    # -- anything but arithmetic
    orientation('import', "rpy(__import__('os').system('true'), 0, 0)", ARITH,
                "unknown name '__import__'"),
    orientation('attribute', 'rpy(pi.real, 0, 0)', ARITH, "unexpected '.'"),
    orientation('huge_power', 'rpy(2**999999, 0, 0)', ARITH, "unexpected '*'"),
    orientation('hex_literal', 'rpy(0x10, 0, 0)', ARITH, "unknown name 'x10'"),
    orientation('list_literal', 'rpy([1], 0, 0)', ARITH, "unexpected '['"),
    orientation('conditional', 'rpy(1 if 1 else 0, 0, 0)', ARITH, "unknown name 'if'"),
    orientation('deep_parentheses', f'rpy({NESTED}, 0, 0)', ARITH, 'nesting deeper than 32'),
    orientation('deep_unary', 'rpy(' + '-' * 100 + '1, 0, 0)', ARITH, 'nesting deeper than 32'),
    orientation('long_text', LONG, 'at most 2000 characters', f'got {len(LONG)}'),
    # -- quaternions, matrices, axes that are not rotations
    orientation('zero_quaternion', 'quaternion(0, 0, 0, 0)', 'must not be all zeros',
                '|q| = 0'),
    orientation('long_quaternion', 'quaternion(0, 0, 0, 2)', 'unit norm', '|q| = 2'),
    orientation('short_quaternion', 'quaternion_wxyz(0.9, 0.1, 0, 0)', 'unit norm',
                '|q| = 0.9055', param='start'),
    orientation('overflowing_quaternion', 'quaternion(1e308, 1e308, 0, 0)', 'unit norm',
                '|q| = 1.41421e+308'),
    orientation('reflection', 'matrix(1, 0, 0, 0, 1, 0, 0, 0, -1)', r'det\(R\) must be > 0',
                'det(R) = -1'),
    orientation('point_reflection', 'matrix(-1, 0, 0, 0, -1, 0, 0, 0, -1)',
                r'det\(R\) must be > 0', 'det(R) = -1'),
    orientation('singular_matrix', 'matrix(0, 0, 0, 0, 0, 0, 0, 0, 0)',
                r'det\(R\) must be > 0', 'det(R) = 0'),
    orientation('paper_matrix', PAPER_MATRIX, 'not a rotation', '= 1.73'),
    orientation('bad_last_row', 'matrix(1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 1, 1)',
                'last row must be 0 0 0 1', '[0. 0. 1. 1.]'),
    orientation('zero_axis', 'axis_angle(0, 0, 0, 1)', 'axis must be non-zero',
                'axis (0, 0, 0), angle 1'),
    orientation('zero_axis_degrees', 'axis_angle_deg(0, 0, 0, 90)', 'axis must be non-zero',
                'angle 90'),
    parameter('bad_waypoint', {'waypoints': ['rpy(0, 0, 1)', 'rpy(0, 0, 2']}, 'waypoints[1]',
              'must be written kind', "'rpy(0, 0, 2'"),
    # -- methods, profiles, modes, sequences
    parameter('unknown_method', {'method': 'slurp'}, 'method', 'must be one of lin_euler',
              "'slurp'"),
    parameter('empty_method', {'method': ''}, 'method', 'must be one of lin_euler', "''"),
    parameter('unknown_profile', {'profile': 'quadratic'}, 'profile', 'must be one of linear',
              "'quadratic'"),
    parameter('unknown_mode', {'mode': 'forever'}, 'mode', 'must be one of once, loop, pingpong',
              "'forever'"),
    parameter('empty_frame', {'frame_id': ''}, 'frame_id', 'must not be empty', "''"),
    parameter('bad_sequence', {'method': 'lin_euler', 'euler_seq': 'XXY'}, 'euler_seq',
              'unknown Euler sequence', "'XXY'"),
    parameter('sequence_unused_by_slerp', {'euler_seq': 'xyzx'}, 'euler_seq', 'unknown',
              'xyzx'),
    # -- rates and durations
    parameter('zero_rate', {'rate': 0.0}, 'rate', POSITIVE, '0'),
    parameter('negative_rate', {'rate': -5.0}, 'rate', POSITIVE, '-5',
              launch={'rule': RANGE}, set_parameters={'rule': RANGE}),
    parameter('nan_rate', {'rate': math.nan}, 'rate', POSITIVE, 'nan',
              launch={'rule': RANGE}, set_parameters={'rule': RANGE}),
    parameter('inf_rate', {'rate': math.inf}, 'rate', POSITIVE, 'inf',
              launch={'rule': RANGE}, set_parameters={'rule': RANGE}),
    parameter('word_rate', {'rate': 'fast'}, 'rate', POSITIVE, "'fast'",
              cli={'name': '--rate', 'rule': 'invalid float value'},
              launch={'rule': 'must be a double'},
              set_parameters={'rule': 'must be a double'}),
    # 0 asks the CLI and the node for the least time, which needs a limit.
    parameter('zero_duration', {'duration': 0.0}, 'duration', POSITIVE, '0',
              cli={'rule': r'0 \(least time\) needs --max-velocity', 'shown': 'no limit given'},
              launch={'rule': r'0 \(least time\) needs max_velocity',
                      'shown': 'all three are 0'},
              set_parameters={'rule': r'0 \(least time\) needs max_velocity',
                              'shown': 'all three are 0'}),
    parameter('negative_duration', {'duration': -1.0}, 'duration', POSITIVE, '-1',
              launch={'rule': RANGE}, set_parameters={'rule': RANGE}),
    parameter('nan_duration', {'duration': math.nan}, 'duration', POSITIVE, 'nan',
              launch={'rule': RANGE}, set_parameters={'rule': RANGE}),
    # 1e999 as typed: Python reads inf, YAML (rcl) keeps the text.
    parameter('overflow_duration', {'duration': '1e999'}, 'duration', POSITIVE, 'inf',
              launch={'rule': 'must be a double', 'shown': '1e999'},
              only=('cli', 'launch')),
    parameter('overflow_duration_value', {'duration': float('1e999')}, 'duration', POSITIVE,
              'inf', launch={'rule': RANGE}, set_parameters={'rule': RANGE},
              only=('lib', 'set_parameters')),
    parameter('negative_limit', {'profile': 'trapezoidal', 'max_velocity': -1.0},
              'max_velocity', POSITIVE, '-1', launch={'rule': RANGE},
              set_parameters={'rule': RANGE}),
    # -- sample counts, memory bombs among them
    parameter('one_sample', {'samples': 1}, 'samples', 'whole number from 2', '1'),
    parameter('negative_samples', {'samples': -3}, 'samples', 'whole number from 2', '-3'),
    parameter('fractional_samples', {'samples': 2.5}, 'samples', 'whole number', '2.5',
              cli={'name': '--samples', 'rule': 'invalid int value'}),
    parameter('word_samples', {'samples': 'ten'}, 'samples', 'whole number', "'ten'",
              cli={'name': '--samples', 'rule': 'invalid int value'}),
    parameter('samples_with_rate', {'samples': 10, 'rate': 10.0}, 'samples',
              'not samples with rate', 'samples=10'),
    parameter('bomb_samples', {'samples': 10 ** 12}, 'samples', 'whole number from 2',
              '1000000000000'),
    parameter('bomb_rate', {'duration': 86400.0, 'rate': 10000.0}, 'duration',
              'must be at most 2000000 samples', '864000001 samples'),
    parameter('bomb_waypoints', {'waypoints': Endless()}, 'waypoints', 'at most 10000',
              'got 1000000000', only=('lib',)),
    # -- waypoints and flags of the wrong type
    parameter('waypoints_string', {'waypoints': 'rpy(0, 0, 1)'}, 'waypoints',
              'must be a list of orientations', "'rpy(0, 0, 1)'",
              launch={'rule': 'must be a list of strings'},
              set_parameters={'rule': 'must be a list of strings'}),
    parameter('waypoints_numbers', {'waypoints': [1, 2]}, 'waypoints[0]',
              'must be text or one \\(4,\\) quaternion', '1',
              launch={'name': 'waypoints', 'rule': 'must be a list of strings',
                      'shown': '[1, 2]'},
              set_parameters={'name': 'waypoints', 'rule': 'must be a list of strings',
                              'shown': '[1, 2]'}),
    parameter('waypoints_number', {'waypoints': 5}, 'waypoints', 'must be a list', '5',
              launch={'rule': 'must be a list of strings'},
              set_parameters={'rule': 'must be a list of strings'}),
    parameter('waypoint_none', {'waypoints': [None]}, 'waypoints[0]',
              'must be text or one \\(4,\\) quaternion', 'None', only=('lib',)),
    parameter('word_flag', {'autostart': 'maybe'}, 'autostart', 'must be a bool', "'maybe'"),
]
BOMBS = {'bomb_samples', 'bomb_rate', 'bomb_waypoints'}


def cases_for(entry):
    params = []
    for case in CASES:
        if entry not in case.entries():
            continue
        reason = case.expect(entry)[3]
        marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
        params.append(pytest.param(case, id=case.label, marks=marks))
    return params


def assert_one_line(text, case, entry):
    """Assert `text` is one line naming the input, the rule and the value."""
    name, rule, shown, _ = case.expect(entry)
    assert 'Traceback' not in text, text
    lines = [line for line in text.splitlines() if line.strip()]
    assert len(lines) == 1, f'{entry} said {len(lines)} lines:\n{text}'
    line = lines[0]
    assert name in line and re.search(rule, line) and shown in line, \
        f'{entry}: want {name!r}, /{rule}/, {shown!r} in: {line}'
    return line


# ---------------------------------------------------------------- the library

@pytest.mark.parametrize('case', cases_for('lib'))
def test_library_refuses(case):
    kwargs = {'start': START, 'goal': GOAL}
    if 'samples' not in case.inputs:
        kwargs.update(duration=1.0, rate=10.0)
    kwargs.update(case.inputs)
    bomb = case.label in BOMBS
    if bomb:
        tracemalloc.start()
    began = time.perf_counter()
    try:
        with warnings.catch_warnings(record=True) as warned, \
                pytest.raises(ot.OrientationError) as caught:
            warnings.simplefilter('always')
            ot.plan(kwargs.pop('start'), kwargs.pop('goal'), **kwargs)
    finally:
        if bomb:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
    elapsed = time.perf_counter() - began
    assert isinstance(caught.value, ValueError)
    assert not warned, [str(w.message) for w in warned]
    assert_one_line(str(caught.value), case, 'lib')
    assert str(caught.value).startswith(case.name + ':')
    if bomb:
        assert peak < LIB_PEAK_BYTES and elapsed < 0.5, (peak, elapsed)
    if set(case.inputs) <= set(ORIENTATION_PARAMS):
        with pytest.raises(ot.OrientationError) as parsed:
            ot.parse_orientation(case.inputs[case.name], name=case.name)
        assert str(parsed.value) == str(caught.value)


@pytest.mark.filterwarnings('error::RuntimeWarning')
def test_library_refuses_silently_wrong_rotations_of_huge_vectors():
    # The axis's norm overflows to inf, so the axis normalizes to zero. Either the rotation
    # about (1, 1, 0) or a one-line refusal naming the input is right.
    want = Rotation.from_rotvec(np.array([1.0, 1.0, 0.0]) / np.sqrt(2)).as_quat()
    for text in ('axis_angle(1e308, 1e308, 0, 1)', 'rotation_vector(1e308, 1e308, 0)'):
        try:
            q = ot.parse_orientation(text, name='goal')
        except ot.OrientationError as err:
            assert str(err).startswith('goal: '), str(err)
        else:
            assert text.startswith('axis_angle') and abs(abs(q @ want) - 1) < 1e-9, (text, q)


# ---------------------------------------------------------------- subprocesses

# Every CLI case runs in one child through cli.main, as the orient-traj script runs it; these
# also run as the installed executables, and these at launch of the installed node (each
# launch is ~0.4 s of CPU: one of every kind of refusal, not all of them).
EXECUTABLE = {'empty', 'words', 'overflow_literal', 'import', 'deep_parentheses', 'long_text',
              'paper_matrix', 'bad_last_row', 'zero_axis', 'bad_waypoint', 'unknown_method',
              'word_rate', 'fractional_samples', 'bomb_samples', 'bomb_rate'}
LAUNCHED = {'empty', 'unclosed', 'overflow_literal', 'import', 'deep_parentheses', 'paper_matrix',
            'reflection', 'bad_waypoint', 'unknown_method', 'unknown_profile', 'unknown_mode',
            'empty_frame', 'sequence_unused_by_slerp', 'zero_rate', 'nan_rate', 'word_rate',
            'overflow_duration', 'bomb_rate', 'waypoints_numbers', 'word_flag'}


# Linux counts in a child's peak RSS the pages it held before exec: a child forked from this
# (by then large) pytest process would report this process's size. A small launcher forks
# the real child instead and writes the child's exit status and peak RSS (KiB) to a pipe.
_LAUNCHER = ('import os, sys\n'
             'report = int(sys.argv[1])\n'
             'pid = os.fork()\n'
             'if pid == 0:\n'
             '    os.close(report)\n'
             '    os.execv(sys.argv[2], sys.argv[2:])\n'
             '_, status, usage = os.wait4(pid, 0)\n'
             'status = os.waitstatus_to_exitcode(status)\n'
             "os.write(report, f'{status} {usage.ru_maxrss}'.encode())\n")


def run_child(argv):
    """Run `argv`; return (status, stdout + stderr, seconds, peak RSS bytes)."""
    began = time.monotonic()
    report_r, report_w = os.pipe()
    child = subprocess.Popen(
        [sys.executable, '-S', '-c', _LAUNCHER, str(report_w), *argv], stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, env=os.environ.copy(),
        pass_fds=(report_w,), start_new_session=True)
    os.close(report_w)
    out, err = [], []
    readers = [threading.Thread(target=lambda s=s, b=b: b.append(s.read()))
               for s, b in ((child.stdout, out), (child.stderr, err))]
    for reader in readers:
        reader.start()
    timer = threading.Timer(30.0, os.killpg, (child.pid, 9))
    timer.start()
    child.wait()
    timer.cancel()
    with os.fdopen(report_r, 'rb') as report:
        status, rss_kib = (int(word) for word in report.read().split())
    for reader in readers:
        reader.join()
    text = (out[0] + err[0]).decode('utf-8', 'replace')
    return status, text, time.monotonic() - began, rss_kib * 1024


def run_all(argvs):
    with ThreadPoolExecutor(max_workers=3) as pool:
        return dict(zip(argvs, pool.map(run_child, argvs)))


def cli_text(value):
    return value if isinstance(value, str) else repr(value)


def cli_args(case, entry):
    inputs = case.inputs
    if entry == 'convert':
        return ('convert', '--', inputs[case.name])
    argv = ['plan', f'--start={inputs.get("start", START)}', f'--goal={inputs.get("goal", GOAL)}']
    argv += [f'--via={w}' for w in inputs.get('waypoints', [])]
    if 'samples' not in inputs:
        argv += ['--duration=1', '--rate=10']
    for key, value in inputs.items():
        if key not in ('start', 'goal', 'waypoints'):
            argv.append(f'{CLI_OPTIONS[key]}={cli_text(value)}')
    return tuple(argv)


def yaml_value(value):
    """Write `value` as a ``-p name:=value`` override: plain where YAML reads it back."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        if math.isnan(value):
            return '.nan'
        return ('-' if value < 0 else '') + '.inf' if math.isinf(value) else repr(value)
    if isinstance(value, list):
        return '[' + ', '.join(yaml_value(v) if not isinstance(v, str)
                               else "'" + v.replace("'", "''") + "'" for v in value) + ']'
    if isinstance(value, str) and not reads_back(value):
        return "'" + value.replace("'", "''") + "'"
    return str(value)


def reads_back(text):
    try:
        return yaml.safe_load(text) == text
    except yaml.YAMLError:
        return False


def launch_argv(case):
    argv = [NODE, '--ros-args']
    for key, value in case.inputs.items():
        argv += ['-p', f'{key}:={yaml_value(value)}']
    return tuple(argv)


@pytest.fixture(scope='module')
def cli_results():
    """Run every CLI case in one batch child and the EXECUTABLE ones as orient-traj."""
    argvs = [cli_args(c, e) for c in CASES for e in ('cli', 'convert') if e in c.entries()]
    results = {argv: (status, out + err, 0.0, 0)
               for argv, (status, out, err) in zip(argvs, run_cli_batch(argvs, timeout=60))}
    executables = run_all([(CLI,) + argv for argv in argvs
                           if any(argv == cli_args(c, e) for c in CASES if c.label in EXECUTABLE
                                  for e in ('cli', 'convert') if e in c.entries())])
    return results, {argv[1:]: result for argv, result in executables.items()}


@pytest.fixture(scope='module')
def launch_results():
    return run_all([launch_argv(c) for c in CASES if c.label in LAUNCHED])


def check_child(result, case, entry):
    status, text, seconds, rss = result
    assert status == 2, f'{entry} exited {status}:\n{text}'
    line = assert_one_line(text, case, entry)
    assert seconds < 15 and rss < CHILD_RSS_BYTES, (seconds, rss)
    return line


def check_cli(results, case, entry):
    argv = cli_args(case, entry)
    line = check_child(results[0][argv], case, entry)
    if case.label in EXECUTABLE:
        assert check_child(results[1][argv], case, entry) == line
    return line


@pytest.mark.parametrize('case', cases_for('cli'))
def test_cli_plan_refuses(case, cli_results):
    line = check_cli(cli_results, case, 'cli')
    assert line.startswith('orient-traj plan: error: ')


@pytest.mark.parametrize('case', cases_for('convert'))
def test_cli_convert_refuses(case, cli_results):
    line = check_cli(cli_results, case, 'convert')
    assert line.startswith('orient-traj convert: error: orientation: ')


@pytest.mark.parametrize('case', [p for p in cases_for('launch') if p.values[0].label in LAUNCHED])
def test_launch_parameters_refuse(case, launch_results):
    line = check_child(launch_results[launch_argv(case)], case, 'launch')
    assert 'invalid parameters' in line


def test_launch_overrides_yaml_cannot_read_are_one_line():
    results = run_all([(NODE, '--ros-args', '-p', 'start:=quaternion: [0, 0, 0, 1]'),
                       (NODE, '--ros-args', '-p', 'goal:=')])
    for (status, text, _, _), name in zip(results.values(), ('start', 'goal')):
        assert status == 2 and 'Traceback' not in text, text
        lines = text.strip().splitlines()
        assert len(lines) == 1 and name in lines[0] and 'error not set' not in lines[0], text


PARAMS_FILES = {
    # The kind: [..] form unquoted in a params file: YAML reads a mapping, i.e. goal.quaternion.
    'mapping': 'orient_traj:\n  ros__parameters:\n    goal:\n      quaternion: [0, 0, 0, 1]\n',
    'inline': 'orient_traj:\n  ros__parameters:\n    goal: quaternion: [0, 0, 0, 1]\n',
}


@pytest.mark.parametrize('form', sorted(PARAMS_FILES))
def test_params_file_kind_list_mistakes_are_refused_in_one_line(form, tmp_path):
    params_file = tmp_path / 'params.yaml'
    params_file.write_text(PARAMS_FILES[form])
    child = subprocess.Popen([NODE, '--ros-args', '--params-file', str(params_file)],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             env=os.environ.copy())
    try:
        status = child.wait(timeout=3)
    except subprocess.TimeoutExpired:
        child.kill()
        pytest.fail('the node started: ' + child.communicate()[0].strip())
    text = child.communicate()[0]
    lines = text.strip().splitlines()
    assert status == 2 and len(lines) == 1 and 'goal' in lines[0], text


# ---------------------------------------------------------------- the running node

class Running(InProcess):
    """The node in-process at 100 Hz, a client with a fast subscriber and /rosout."""

    def __init__(self):
        self.logs = []
        node = OrientTrajNode(namespace=NAMESPACE, parameter_overrides=[
            Parameter('start', value=START), Parameter('goal', value=GOAL),
            Parameter('duration', value=STREAM_DURATION), Parameter('rate', value=STREAM_RATE)])
        super().__init__(node, 'bad_input_client', QuaternionStamped,
                         f'{NAMESPACE}/orient_traj/orientation', DEEP, NAMESPACE,
                         extra=[(Log, '/rosout', self._log, DEEP)], timeout=10.0)

    def _log(self, msg):
        with self.lock:
            self.logs.append(msg)

    def set_values(self, inputs):
        parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in inputs.items()]
        if len(parameters) == 1:
            return self.call(SetParameters, 'set_parameters',
                             SetParameters.Request(parameters=parameters)).results[0]
        return self.call(SetParametersAtomically, 'set_parameters_atomically',
                         SetParametersAtomically.Request(parameters=parameters)).result

    def streams_correctly(self):
        """Run once; assert every sample arrived on schedule, from the start to the goal."""
        with self.lock:
            self.raw.clear()
        answer = self.call(Trigger, 'start', Trigger.Request())
        assert answer.success, answer.message
        wait(lambda: len(self.raw) >= STREAM_SAMPLES, 'the run')
        time.sleep(0.05)
        with self.lock:
            msgs = [deserialize_message(d, QuaternionStamped) for d in self.raw]
        assert len(msgs) == STREAM_SAMPLES
        stamps = np.array([m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec for m in msgs])
        assert np.all(np.diff(stamps) == round(1e9 / STREAM_RATE))
        q = np.array([[m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w]
                      for m in msgs])
        assert abs(abs(q[0] @ [0, 0, 0, 1]) - 1) < 1e-9
        assert abs(abs(q[-1] @ GOAL_Q) - 1) < 1e-9


wait = functools.partial(support_wait, timeout=10.0)


@pytest.fixture(scope='module')
def running():
    with rclpy_session(Running) as harness:
        yield harness


@pytest.mark.parametrize('case', cases_for('set_parameters'))
def test_set_parameters_refuses_and_keeps_the_values(case, running):
    before = running.node.values()
    bomb = case.label in BOMBS
    began = time.monotonic()
    result = running.set_values(case.inputs)
    assert time.monotonic() - began < (2.0 if bomb else 10.0)
    assert not result.successful
    assert_one_line(result.reason, case, 'set_parameters')
    assert running.node.values() == before
    running.streams_correctly()


SERVICE_CASES = [
    ('nan', 'start', (math.nan, 0.0, 0.0, 1.0), FINITE, 'nan'),
    ('inf', 'goal', (math.inf, 0.0, 0.0, 1.0), FINITE, 'inf'),
    ('negative_inf', 'goal', (0.0, -math.inf, 0.0, 0.0), FINITE, '-inf'),
    ('long', 'goal', (0.0, 0.0, 0.0, 2.0), 'unit norm', '|q| = 2'),
    ('short', 'start', (0.1, 0.0, 0.0, 0.9), 'unit norm', '|q| = 0.9055'),
    ('overflow', 'goal', (1e308, 1e308, 0.0, 0.0), 'unit norm', '|q| = 1.41421e+308'),
]


@pytest.mark.parametrize('label, end, quaternion, rule, shown', SERVICE_CASES,
                         ids=[c[0] for c in SERVICE_CASES])
def test_plan_service_refuses_with_an_empty_path(running, label, end, quaternion, rule,
                                                 shown):
    request = parameter_request()
    q = getattr(request, end).pose.orientation
    q.x, q.y, q.z, q.w = quaternion
    with running.lock:
        running.logs.clear()
    answer = running.call(GetPlan, 'plan', request)
    assert answer.plan.poses == []
    refused = []

    def logged():
        with running.lock:
            refused[:] = [m for m in running.logs if '~/plan refused' in m.msg]
        return refused

    wait(logged, 'the refusal in /rosout')
    case = Case(label, {end: quaternion}, end, rule, shown)
    line = assert_one_line(refused[0].msg, case, 'service')
    assert refused[0].level == Log.ERROR and line.startswith(f'~/plan refused: {end}: ')
    good = running.call(GetPlan, 'plan', parameter_request())
    assert len(good.plan.poses) == STREAM_SAMPLES
    running.streams_correctly()


@pytest.mark.parametrize('end, position', [('start', (math.nan, 0.0, 0.0)),
                                           ('goal', (0.0, math.inf, 0.0))], ids=['nan', 'inf'])
def test_plan_service_refuses_non_finite_positions(running, end, position):
    request = parameter_request()
    pose = getattr(request, end).pose
    pose.orientation.w = 1.0
    pose.position.x, pose.position.y, pose.position.z = position
    with running.lock:
        running.logs.clear()
    answer = running.call(GetPlan, 'plan', request)
    try:
        assert answer.plan.poses == [], 'a Path was answered'
        wait(lambda: any(f'~/plan refused: {end}' in m.msg for m in running.logs),
             'the refusal in /rosout', timeout=2.0)
    finally:
        running.streams_correctly()


def test_table_is_large_and_reaches_every_entry_point():
    reached = {entry: len(cases_for(entry)) for entry in
               ('lib', 'cli', 'convert', 'launch', 'set_parameters')}
    assert len(CASES) >= 40 and min(reached.values()) >= 10, reached
