"""Launch arguments refused as rcl refuses them, each in one line of ours."""
from orient_traj import OrientationError
from orient_traj.ros import arguments
import pytest
from rclpy.context import Context
from rclpy.impl.implementation_singleton import rclpy_implementation

# -p values: (value, what our line must hold, or None where rcl reads it).
OVERRIDES = [
    ('', "goal: must have a value: ''"),
    ('quaternion: [0, 0, 0, 1]', 'goal: must be one value or a [list], not a YAML mapping '
     '(orientation text is written in the call form, e.g. quaternion(0, 0, 0, 1)): '
     "'quaternion: [0, 0, 0, 1]'"),
    ('{}', 'not a YAML mapping'),
    ('[{a: 1}]', 'not of YAML mappings'),
    ('[1, a]', 'goal: every item must be of one type (rcl reads 1 as an integer, 1.0 as a '
     "double, true as a bool, anything else as a string): '[1, a]'"),
    ('[1, 2.0]', 'of one type'),
    ('[1., 2]', 'of one type'),
    ('[true, 1]', 'of one type'),
    ('[yes, 1]', 'of one type'),
    ('[1, 08]', 'of one type'),
    ('[1, 9223372036854775808]', 'of one type'),
    ('["rpy(0, 0, 1)", rpy(0, 0, 2)]', 'a comma in [..] splits an unquoted orientation'),
    ('"a', "goal: YAML cannot read it (found unexpected end of stream): '\"a'"),
    ('[, a]', 'YAML cannot read it'),
    ('*x', "goal: rcl does not read YAML aliases: '*x'"),
    ('---', 'must have a value'),
    (' ', None), ('~', None), ('null', None), ('[]', None), ('[[1]]', None),
    ('[[1, 2], [3]]', None),
    ('1e999', None), ('yes', None), ('0x10', None), ('.nan', None), ('- a', None),
    ('&a x', None), ('!!str 5', None), ('a # c', None), ('[1, 010, 0x1F]', None),
    ('[1.0, 08]', None), ('[1e5, 2.5, .inf, -.inf, .nan, inf, nan]', None), ('[a, "1"]', None),
    ('[1.0, 9223372036854775808]', None), ('[y, n, on, off, true]', None),
    ('[1_000, a]', None), ('[1e999, a]', None), ('&x [1]', None),
    ("'quaternion: [0, 0, 0, 1]'", None), ('[a, ]', None), ('rpy(0, 0, 1)', None),
    ('["rpy(0, 0, 1)", "axis_angle(0, 0, 0, 1)"]', None), ('[+1, -2, 0]', None),
    ('|\n a', None), ('euler_WUW(0, 2.3562, -pi/2)', None),
]
# Params files: (text, what our line must hold, or None where rcl reads it).
NODE = 'orient_traj:\n  ros__parameters:\n'
PARAMS_FILES = [
    (NODE + '    goal:\n', "line 3: goal: must have a value: ''"),
    (NODE + '    goal: quaternion: [0, 0, 0, 1]\n',
     'line 3: YAML cannot read it (mapping values are not allowed here; orientation text is '
     "written in the call form, e.g. quaternion(0, 0, 0, 1)): 'goal: quaternion: [0, 0, 0, 1]'"),
    (NODE + '    goal: [1, a]\n', 'line 3: goal: every item must be of one type'),
    (NODE + '    waypoints: ["rpy(0, 0, 1)", rpy(0, 0, 2)]\n', 'quote each one'),
    (NODE + '    goal: - a\n', 'line 3: YAML cannot read it (sequence entries'),
    (NODE + '    goal:\n      - a\n      -\n', 'line 3: goal: every item must have a value: '
     "'[a, ]'"),
    (NODE + '    goal: &x a\n    start: *x\n', "line 4: rcl does not read YAML aliases: '*x'"),
    (NODE + '    goal: "a\n', 'line 3: YAML cannot read it (found unexpected end of stream): '
     "'goal: \"a'"),
    (NODE + '    ? [a]\n    : 1\n', "line 3: a key must be a name: '[a]'"),
    (NODE + '    - a\n', 'line 2: ros__parameters: must map parameter names to values'),
    ('orient_traj:\n  goal: 1\n', 'line 2: goal: must be a node name holding ros__parameters'),
    ('orient_traj:\n  ros__parameters: 5\n', 'must map parameter names to values'),
    ('orient_traj:\n  ros__parameters:\n', 'must map parameter names to values'),
    ('orient_traj:\n  - ros__parameters\n', 'must be a node name holding ros__parameters'),
    ('---\n', 'must map node names to ros__parameters'),
    ('[1, 2]\n', "line 1: must map node names to ros__parameters: '[1, 2]'"),
    ('- orient_traj:\n    ros__parameters:\n      rate: 1.0\n', 'must map node names'),
    ('other:\n  ros__parameters:\n    goal: [1, a]\n', 'goal: every item must be of one type'),
    (NODE + '    goal: ""\n', None), (NODE + '    goal: []\n', None),
    (NODE + '    goal: {}\n', None), ('5\n', None), ('', None), ('# c\n', None),
    ('other:\n  ros__parameters:\n    goal: {a: 1}\n', None),
    ('/**:\n  ros__parameters:\n    goal:\n      quaternion: [0, 0, 0, 1]\n', None),
    (NODE + '    goal:\n      - a\n      - b\n', None), (NODE + '    goal: [[1, 2]]\n', None),
    ('ns:\n  orient_traj:\n    ros__parameters:\n      rate: 5.0\n', None),
    (NODE + '    rate: 5.0\n---\nother:\n  ros__parameters:\n    x: 1\n', None),
    (NODE + '    goal: euler_WUW(0, 2.3562, -pi/2)\n    rate: 100.0\n', None),
    (NODE + '    a:\n      b:\n        c: 1\n', None), (NODE + '    1: 2\n', None),
]


def rcl_refuses(argv):
    """Return whether rcl itself refuses `argv` (the oracle)."""
    context = Context()
    try:
        context.init(args=argv)
    except rclpy_implementation.RCLError:
        return True
    context.try_shutdown()
    return False


def ours(argv):
    try:
        arguments.check(argv)
    except OrientationError as err:
        return str(err)
    return None


@pytest.mark.parametrize('value, said', OVERRIDES, ids=[repr(v) for v, _ in OVERRIDES])
def test_an_override_is_refused_exactly_when_rcl_refuses_it(value, said):
    argv = ['orient_traj_node', '--ros-args', '-p', 'goal:=' + value]
    line = ours(argv)
    assert (line is not None) == rcl_refuses(argv), line
    if said is None:
        assert line is None
    else:
        assert said in line and '\n' not in line, line


@pytest.mark.parametrize('text, said', PARAMS_FILES, ids=[repr(t) for t, _ in PARAMS_FILES])
def test_a_params_file_is_refused_exactly_when_rcl_refuses_it(text, said, tmp_path):
    path = tmp_path / 'params.yaml'
    path.write_text(text)
    argv = ['orient_traj_node', '--ros-args', '--params-file', str(path)]
    line = ours(argv)
    assert (line is not None) == rcl_refuses(argv), line
    if said is None:
        assert line is None
    else:
        assert line.startswith(f'params file {path}, ') and said in line, line
        assert '\n' not in line


def test_only_ros_arguments_are_read():
    # Values of other flags, and whatever is outside --ros-args, are not overrides.
    assert ours(['node', '-p', 'goal:=', '--ros-args', '-r', '-p', '--log-level', 'info',
                 '--', '-p', 'goal:=']) is None
    assert ours(['node', '--ros-args', '-p', 'a:=1', '--ros-args', '-p', 'b:=']) == \
        "b: must have a value: ''"
    assert ours(['node', '--ros-args', '-p']) == '-p: must be followed by name:=value: nothing'
    assert ours(['node', '--ros-args', '-p', 'goal']) == \
        "-p: must be followed by name:=value: 'goal'"
    assert ours(['node', '--ros-args', '--params-file']) == \
        '--params-file: must be followed by a file: nothing'
    assert ours(['node', '--ros-args', '--params-file', '/nonexistent/p.yaml']).startswith(
        'params file /nonexistent/p.yaml: must be a readable YAML file: [Errno 2]')


def test_names_only_in_sections_for_every_node_are_told_apart(tmp_path):
    path = tmp_path / 'params.yaml'
    path.write_text('/**:\n  ros__parameters:\n    use_sim_time: false\n    robot_radius: 0.3\n'
                    '    arm:\n      reach: 1.0\n    empty: {}\n'
                    '/ns/*:\n  ros__parameters:\n    speed: 1.0\n'
                    'orient_traj:\n  ros__parameters:\n    robot_radius: 0.3\n')
    argv = ['orient_traj_node', '--ros-args', '--params-file', str(path), '-p',
            'orient_traj:speed:=2.0']
    assert arguments.check(argv) == {'use_sim_time', 'arm.reach', 'empty'}
