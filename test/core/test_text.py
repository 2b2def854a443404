"""Orientation text: parsing, formatting and validation messages."""
import math
import re
import warnings

from hypothesis import assume, given, settings, strategies as st
import numpy as np
import orient_traj as ot
import pytest
from scipy.spatial.transform import Rotation

H = float(math.sqrt(0.5))
PAPER_MATRIX = np.array([[0.0, 1.0, 0.0], [H, 1.0, -H], [-H, 0.0, -H]])
SEQUENCES = [a + b + c for a in 'xyz' for b in 'xyz' for c in 'xyz' if a != b != c]
NUMBER = re.compile(r'[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?')


def same_rotation(a, b, atol=1e-12):
    """Return whether xyzw quaternions a and b are the same rotation (q ~ -q)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return min(np.abs(a - b).max(), np.abs(a + b).max()) <= atol


def assert_rotation(text, want, atol=1e-12, **kwargs):
    """Assert text parses to a unit quaternion of the same rotation as xyzw want."""
    got = ot.parse_orientation(text, **kwargs)
    assert isinstance(got, np.ndarray) and got.shape == (4,)
    assert abs(np.linalg.norm(got) - 1) < 1e-12
    assert same_rotation(got, want, atol), f'{text}: got {got}, want {np.asarray(want)}'


def numbers_in(message):
    """Return every number written in message."""
    return [float(m) for m in NUMBER.findall(message)]


def polar(m):
    """Return the rotation nearest to m (Frobenius), by SVD."""
    u, _, vt = np.linalg.svd(m)
    r = u @ vt
    assert np.linalg.det(r) > 0
    return r


# --- every kind --------------------------------------------------------------------------------

EULER = Rotation.from_euler('ZXZ', [0.3, 2.3562, -np.pi / 2])
KIND_CASES = [
    ('quaternion(0.1, -0.2, 0.3, 0.927)', np.array([0.1, -0.2, 0.3, 0.927]) / np.linalg.norm(
        [0.1, -0.2, 0.3, 0.927])),
    ('quaternion(0, 0, 0, 1)', [0, 0, 0, 1]),
    ('quaternion_wxyz(0.927, 0.1, -0.2, 0.3)', np.array([0.1, -0.2, 0.3, 0.927]) /
     np.linalg.norm([0.1, -0.2, 0.3, 0.927])),
    ('matrix(0, -1, 0, 1, 0, 0, 0, 0, 1)', [0, 0, H, H]),
    ('matrix(0, -1, 0, 5, 1, 0, 0, 6, 0, 0, 1, 7, 0, 0, 0, 1)', [0, 0, H, H]),
    ('euler_ZXZ(0.3, 2.3562, -pi/2)', EULER.as_quat()),
    ('euler_WUW(0.3, 2.3562, -pi/2)', EULER.as_quat()),
    ('euler_zxz(0.3, 2.3562, -pi/2)', Rotation.from_euler('zxz', [0.3, 2.3562, -np.pi / 2])
     .as_quat()),
    ('euler_WVW(0.3, 1, 2)', Rotation.from_euler('ZYZ', [0.3, 1, 2]).as_quat()),
    ('euler_YXY_deg(10, 20, 30)', Rotation.from_euler('YXY', [10, 20, 30], degrees=True)
     .as_quat()),
    ('euler_WUW_deg(0, 135, -90)', Rotation.from_euler('ZXZ', [0, 135, -90], degrees=True)
     .as_quat()),
    ('rpy(0.1, 0.2, 0.3)', Rotation.from_euler('xyz', [0.1, 0.2, 0.3]).as_quat()),
    ('rpy_deg(0, 0, 90)', [0, 0, H, H]),
    ('axis_angle(0, 0, 2, pi/2)', [0, 0, H, H]),
    ('axis_angle_deg(0, 0, 2, 90)', [0, 0, H, H]),
    ('axis_angle(0.0707, 0.7071, 0.7071, 0)', [0, 0, 0, 1]),
    ('axis_angle(0, 0, 0, 0)', [0, 0, 0, 1]),
    ('rotation_vector(0, 0, pi/2)', [0, 0, H, H]),
    ('rotation_vector_deg(0, 0, 90)', [0, 0, H, H]),
    ('rotation_vector(0, 0, 0)', [0, 0, 0, 1]),
]


@pytest.mark.parametrize('text,want', KIND_CASES)
def test_every_kind_parses(text, want):
    assert_rotation(text, want, atol=1e-12)


@pytest.mark.parametrize('seq', SEQUENCES)
def test_every_sequence_parses_intrinsic_and_extrinsic(seq):
    angles = [0.4, -1.1, 2.5]
    for s in (seq, seq.upper()):
        assert_rotation(f'euler_{s}(0.4, -1.1, 2.5)', Rotation.from_euler(s, angles).as_quat())
        assert_rotation(f'euler_{s}_deg(0.4, -1.1, 2.5)',
                        Rotation.from_euler(s, angles, degrees=True).as_quat())


def test_kind_names_are_case_insensitive_but_sequence_letters_are_not():
    q = Rotation.from_euler('xyz', [0.1, 0.2, 0.3]).as_quat()
    for text in ('RPY(0.1, 0.2, 0.3)', 'Rpy(0.1, 0.2, 0.3)', 'EULER_xyz(0.1, 0.2, 0.3)',
                 'rpy_DEG(5.729577951308232, 11.459155902616464, 17.188733853924695)'):
        assert_rotation(text, q, atol=1e-12)
    assert_rotation('QUATERNION_WXYZ(0, 1, 0, 0)', [1, 0, 0, 0])
    assert_rotation('Axis_Angle(1, 0, 0, pi)', [1, 0, 0, 0])
    assert_rotation('ROTATION_VECTOR(pi, 0, 0)', [1, 0, 0, 0])
    assert_rotation('MATRIX(1, 0, 0, 0, 1, 0, 0, 0, 1)', [0, 0, 0, 1])
    intrinsic = ot.parse_orientation('euler_ZXZ(0.3, 1.0, 0.5)')
    extrinsic = ot.parse_orientation('euler_zxz(0.3, 1.0, 0.5)')
    assert not same_rotation(intrinsic, extrinsic, atol=1e-3)
    assert_rotation('Euler_ZXZ(0.3, 1.0, 0.5)', intrinsic)
    with pytest.raises(ot.OrientationError, match='zXz'):
        ot.parse_orientation('euler_zXz(0.3, 1.0, 0.5)')


# --- arithmetic --------------------------------------------------------------------------------

@pytest.mark.parametrize('expr,value', [
    ('pi', math.pi), ('-pi', -math.pi), ('pi/2', math.pi / 2), ('3*pi/4', 3 * math.pi / 4),
    ('-pi/2', -math.pi / 2), ('pi/2/2', math.pi / 4), ('2-1-1', 0.0), ('1+2*3', 7.0),
    ('(1+2)*3', 9.0), ('-(1+2)', -3.0), ('-(-pi)', math.pi), ('2*-1', -2.0),
    ('2 * ( pi - 1 )', 2 * (math.pi - 1)),
    ('1e-1', 0.1), ('.5', 0.5), ('5.', 5.0), ('1.5E+1/10', 1.5), ('((((1))))', 1.0),
    ('pi*pi/pi', math.pi), ('  0.25  ', 0.25), ('1/3', 1 / 3), ('-1/-2', 0.5),
])
def test_arithmetic(expr, value):
    # rotation_vector along x keeps the written value readable from the rotation (|v| < pi).
    got = ot.parse_orientation(f'rpy({expr}, 0, 0)')
    want = Rotation.from_euler('xyz', [value, 0, 0]).as_quat()
    assert same_rotation(got, want, 1e-14), (expr, got, want)


ATOMS = st.one_of(st.integers(0, 99).map(str),
                  st.sampled_from(['pi', '0.5', '2.25', '1e-1', '.75', '3.', '1.5E+1']))
EXPRESSIONS = st.recursive(ATOMS, lambda inner: st.one_of(
    st.tuples(inner, st.sampled_from('+-*/'), inner).map(' '.join),
    inner.map('({})'.format),
    inner.map('-{}'.format),
), max_leaves=8)


@settings(derandomize=True, max_examples=300, deadline=None, database=None)
@given(expr=EXPRESSIONS)
def test_property_arithmetic_follows_the_usual_precedence(expr):
    # The grammar is a subset of Python's: Python's own evaluation of the generated text is
    # the oracle (the text is made here, of digits, pi and + - * / ( ) only).
    assume(expr.count('(') + expr.count('-') <= 16)
    try:
        value = eval(expr, {'__builtins__': {}}, {'pi': math.pi})  # noqa: S307
    except ZeroDivisionError:
        assume(False)
    assume(abs(value) < 1e6)
    got = ot.parse_orientation(f'rpy({expr}, 0, 0)')
    want = Rotation.from_euler('xyz', [value, 0, 0]).as_quat()
    assert same_rotation(got, want, 1e-9 * max(1.0, abs(value))), (expr, value)


def test_whitespace_is_free():
    want = Rotation.from_euler('ZXZ', [0, 3 * math.pi / 4, -math.pi / 2]).as_quat()
    for text in ('euler_ZXZ(0,3*pi/4,-pi/2)', '  euler_ZXZ ( 0 , 3 * pi / 4 , - pi / 2 )  ',
                 'euler_ZXZ(\t0,\t3*pi/4,\t-pi/2)'):
        assert_rotation(text, want, atol=1e-15)


def test_quoted_yaml_list_form_if_accepted_is_the_same_rotation():
    # The parser *may* accept `kind: [v1, ...]`; if it does it must mean the call form.
    for text, call in (('rpy: [0, 0, pi/2]', 'rpy(0, 0, pi/2)'),
                       ('euler_WUW: [0, 2.3562, -pi/2]', 'euler_WUW(0, 2.3562, -pi/2)'),
                       ('quaternion_wxyz:[1, 0, 0, 0]', 'quaternion_wxyz(1, 0, 0, 0)')):
        try:
            got = ot.parse_orientation(text, name='goal')
        except ot.OrientationError as err:
            assert str(err).startswith('goal')
            continue
        assert same_rotation(got, ot.parse_orientation(call), 1e-15)


# --- format -> parse round trip ----------------------------------------------------------------

FORMAT_KINDS = ['quaternion', 'quaternion_wxyz', 'matrix', 'rpy', 'rpy_deg', 'axis_angle',
                'axis_angle_deg', 'rotation_vector', 'rotation_vector_deg', 'euler_WUW',
                'euler_WVW_deg'] + [
    'euler_' + s + d for base in SEQUENCES for s in (base, base.upper()) for d in ('', '_deg')]


@pytest.mark.parametrize('kind', FORMAT_KINDS)
def test_format_parse_round_trip(kind):
    rot = Rotation.random(200, random_state=np.random.default_rng(len(kind) * 7 + ord(kind[-1])))
    quats = np.vstack([rot.as_quat(), [[0, 0, 0, 1], [1, 0, 0, 0], [0, 0, H, H]]])
    for q in quats:
        text = ot.format_orientation(q, kind)
        assert isinstance(text, str) and '\n' not in text
        name = text.split('(')[0]
        assert text.endswith(')') and name.lower().startswith(kind.split('_')[0].lower())
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')  # 90 degree cases may sit at gimbal lock
            back = ot.parse_orientation(text)
        assert same_rotation(back, q, 1e-12), f'{text} -> {back}, want {q}'


def test_format_default_kind_is_quaternion():
    text = ot.format_orientation(np.array([0.0, 0.0, H, H]))
    assert text.startswith('quaternion(')
    assert same_rotation(ot.parse_orientation(text), [0, 0, H, H], 1e-15)


def test_format_values_are_the_kind_values():
    q = Rotation.from_euler('ZXZ', [0.1, 1.2, -2.0]).as_quat()
    text = ot.format_orientation(q, 'euler_ZXZ')
    assert np.allclose(numbers_in(text[len('euler_ZXZ'):]), [0.1, 1.2, -2.0], atol=1e-12)
    text = ot.format_orientation([0, 0, H, H], 'rpy_deg')
    assert np.allclose(numbers_in(text[len('rpy_deg'):]), [0, 0, 90], atol=1e-12)


@pytest.mark.parametrize('precision', [0, 2, 3, 6])
def test_precision_rounds_for_reading(precision):
    q = Rotation.from_euler('xyz', [0.123456789, -1.23456789, 2.87654321]).as_quat()
    full = ot.format_orientation(q, 'rpy')
    short = ot.format_orientation(q, 'rpy', precision=precision)
    assert short.startswith('rpy(') and len(short) < len(full)
    got, want = numbers_in(short[3:]), numbers_in(full[3:])
    assert len(got) == 3
    assert np.allclose(got, want, atol=0.5 * 10.0 ** -precision + 1e-12, rtol=0)
    for token in NUMBER.findall(short[3:]):
        decimals = token.split('.')[1] if '.' in token else ''
        assert len(decimals) <= precision, short


def test_parse_pose_position_from_4x4_only():
    pos, q = ot.parse_pose('matrix(0, -1, 0, 5, 1, 0, 0, 6, 0, 0, 1, -7.5, 0, 0, 0, 1)')
    assert np.array_equal(pos, [5.0, 6.0, -7.5]) and same_rotation(q, [0, 0, H, H], 1e-15)
    pos, q = ot.parse_pose('rpy_deg(0, 0, 90)')
    assert np.array_equal(pos, np.zeros(3)) and same_rotation(q, [0, 0, H, H], 1e-15)
    pos, q = ot.parse_pose('matrix(1, 0, 0, 0, 1, 0, 0, 0, 1)')
    assert np.array_equal(pos, np.zeros(3))


def test_quaternion_within_tolerance_is_normalized():
    assert_rotation('quaternion(0, 0, 0, 1.009)', [0, 0, 0, 1])
    assert_rotation('quaternion_wxyz(0.270, 0.653, 0.653, -0.270)',
                    np.array([0.653, 0.653, -0.270, 0.270]) / np.linalg.norm(
                        [0.653, 0.653, -0.270, 0.270]))


def test_near_rotation_matrix_is_projected():
    m = np.eye(3)
    m[2, 2] = 1.0001
    q = ot.parse_orientation('matrix(' + ', '.join(repr(float(v)) for v in m.ravel()) + ')')
    assert same_rotation(q, Rotation.from_matrix(polar(m)).as_quat(), 1e-12)


# --- validation: >= 30 bad inputs, each message naming input, rule and value -------------------

PAPER_TEXT = 'matrix(0, 1, 0, sqrt2/2, 1, -sqrt2/2, -sqrt2/2, 0, -sqrt2/2)'.replace(
    'sqrt2/2', repr(H))
PAPER_DEFECT = float(np.linalg.norm(PAPER_MATRIX.T @ PAPER_MATRIX - np.eye(3)))  # sqrt(3)

# (text, regexes that must all match the message (case-insensitive), a measured number or None)
BAD = [
    ('quaternion(0, 0, 0, 0)', [r'zero|norm'], None),
    ('quaternion(0, 0, 0, 2)', [r'norm', r'unit|1e-2|0\.01'], 2.0),
    ('quaternion(0, 0, 0, 1.02)', [r'norm', r'1e-2|0\.01'], 1.02),
    ('quaternion(0, 0, 0, 0.98)', [r'norm', r'1e-2|0\.01'], 0.98),
    ('quaternion_wxyz(0.5, 0.5, 0.5)', [r'4', r'3'], None),
    ('quaternion(0, 0, 0, 9e999)', [r'finite|inf'], None),
    ('rpy(0, 0)', [r'3', r'2'], None),
    ('rpy(0, 0, 0, 0)', [r'3', r'4'], None),
    ('matrix(1, 0, 0, 0, 1, 0, 0, 0)', [r'9', r'16', r'8'], None),
    ('axis_angle(1, 0, 0)', [r'4', r'3'], None),
    ('rotation_vector(0, 0)', [r'3', r'2'], None),
    ('euler_ZXZ()', [r'3', r'0'], None),
    ('foo(1, 2, 3)', [r'unknown|kind', r'foo'], None),
    ('euler_ZZX(0, 0, 0)', [r'sequence', r'ZZX'], None),
    ('euler_XYZW(0, 0, 0)', [r'XYZW'], None),
    ('euler_xYz(0, 0, 0)', [r'sequence', r'xYz'], None),
    ('euler_ABC(0, 0, 0)', [r'sequence', r'ABC'], None),
    ('quaternion_deg(0, 0, 0, 1)', [r'quaternion', r'deg'], None),
    ('matrix_deg(1, 0, 0, 0, 1, 0, 0, 0, 1)', [r'matrix', r'deg'], None),
    (PAPER_TEXT, [r'rotation|orthonormal', r'1e-3|0\.001'], PAPER_DEFECT),
    ('matrix(1, 0, 0, 0, 1, 0, 0, 0, 1.01)', [r'rotation|orthonormal', r'1e-3|0\.001'],
     float(np.linalg.norm(np.diag([1, 1, 1.01]) ** 2 - np.eye(3)))),
    ('matrix(1, 0, 0, 0, 1, 0, 0, 0, -1)', [r'det'], -1.0),
    ('matrix(-1, 0, 0, 0, -1, 0, 0, 0, -1)', [r'det'], -1.0),
    ('matrix(0, 0, 0, 0, 0, 0, 0, 0, 0)', [r'det|rotation'], None),
    ('matrix(1, 0, 0, 1, 0, 1, 0, 2, 0, 0, 1, 3, 0, 0, 1, 1)', [r'row', r'0 0 0 1|0, 0, 0, 1'],
     None),
    ('matrix(1, 0, 0, 1, 0, 1, 0, 2, 0, 0, 1, 3, 0, 0, 0, 2)', [r'row', r'0 0 0 1|0, 0, 0, 1'],
     None),
    ('axis_angle(0, 0, 0, 1)', [r'axis', r'zero|non-zero|nonzero'], None),
    ('axis_angle_deg(0, 0, 0, 90)', [r'axis', r'zero|non-zero|nonzero'], None),
    ('rpy(__import__("os"), 0, 0)', [r'__import__'], None),
    ("rpy(__import__('os').system('true'), 0, 0)", [r'__import__'], None),
    ('rpy(a.b, 0, 0)', [r'a\.b|[\'"]a[\'"]'], None),
    ('rpy(2**1000, 0, 0)', [r'\*'], None),
    ('rpy(9e999, 0, 0)', [r'finite|inf'], None),
    ('rpy(1e300*1e300, 0, 0)', [r'finite|inf'], None),
    ('rpy(1/0, 0, 0)', [r'zero|division|finite'], None),
    ('rpy(0, 0, x)', [r"'x'|\bx\b"], None),
    ('rpy(nan, 0, 0)', [r'nan'], None),
    ('rpy(inf, 0, 0)', [r'inf'], None),
    ('rpy(sin(1), 0, 0)', [r'sin'], None),
    ('rpy(pi pi, 0, 0)', [r'pi pi'], None),
    ('rpy(1 +, 0, 0)', [r'number|missing|expect|unexpected'], None),
    ('rpy(0,, 0)', [r'empty|missing|number'], None),
    ('rpy((1, 0, 0)', [r'\)|paren'], None),
    ('rpy(0, 0, 0', [r'kind|\(|written'], None),
    ('rpy 0, 0, 0', [r'kind|\(|written'], None),
    ('', [r'kind|\(|written|empty'], None),
    ('rpy(0, 0, 0) trailing', [r'kind|\(|written|trailing'], None),
    ('rpy("1", 0, 0)', [r'"1"'], None),
    ('rpy(1e, 0, 0)', [r'1e'], None),
]


@pytest.mark.parametrize('text,rules,value', BAD)
def test_bad_text_message(text, rules, value):
    with pytest.raises(ot.OrientationError) as info:
        ot.parse_orientation(text, name='goal')
    message = str(info.value)
    assert '\n' not in message, message
    assert message.startswith('goal'), message
    for rule in rules:
        assert re.search(rule, message, re.IGNORECASE), f'{rule!r} not in {message!r}'
    if value is not None:
        assert any(abs(n - value) <= 0.01 * max(1.0, abs(value)) for n in numbers_in(message)), (
            f'measured value {value:.3g} not in {message!r}')


def test_bad_input_count():
    assert len(BAD) >= 30


def test_default_name_and_other_names():
    with pytest.raises(ot.OrientationError, match=r'^orientation\b'):
        ot.parse_orientation('rpy(0, 0)')
    with pytest.raises(ot.OrientationError, match=r'^waypoints\[2\]'):
        ot.parse_orientation('rpy(0, 0)', name='waypoints[2]')


def test_non_string_is_refused():
    for bad in (None, 3, [0, 0, 0, 1]):
        with pytest.raises(ot.OrientationError, match='^goal'):
            ot.parse_orientation(bad, name='goal')


def test_deep_nesting_is_refused_or_computed_never_crashes():
    for depth in (40, 1000, 100000):
        text = 'rpy(' + '(' * depth + '1' + ')' * depth + ', 0, 0)'
        try:
            got = ot.parse_orientation(text, name='goal')
        except ot.OrientationError as err:
            assert str(err).startswith('goal') and '\n' not in str(err)
            assert len(str(err)) < 500, 'the message must stay one readable line'
            continue
        assert same_rotation(got, Rotation.from_euler('xyz', [1, 0, 0]).as_quat(), 1e-15)
    text = 'rpy(' + '-' * 100000 + '1, 0, 0)'
    try:
        got = ot.parse_orientation(text, name='goal')
    except ot.OrientationError as err:
        assert str(err).startswith('goal') and len(str(err)) < 500
    else:
        assert same_rotation(got, Rotation.from_euler('xyz', [1, 0, 0]).as_quat(), 1e-15)


def test_huge_exponent_is_refused_not_computed():
    for text in ('rpy(2**1000**1000, 0, 0)', 'rpy(9' + '9' * 5000 + ', 0, 0)'):
        with pytest.raises(ot.OrientationError, match='^goal'):
            ot.parse_orientation(text, name='goal')


def test_paper_matrix_rejected_with_the_deviation():
    with pytest.raises(ot.OrientationError) as info:
        ot.parse_orientation(PAPER_TEXT, name='goal')
    message = str(info.value)
    assert message.startswith('goal: matrix is not a rotation'), message
    assert re.search(r'R.?T?.?R\s*[−-]\s*I|orthonormal', message), message
    assert any(abs(n - PAPER_DEFECT) < 0.01 for n in numbers_in(message)), message


def test_orthonormalize_projects_the_paper_matrix():
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        got = ot.parse_orientation(PAPER_TEXT, name='goal', orthonormalize=True)
    want = Rotation.from_matrix(polar(PAPER_MATRIX)).as_quat()
    assert same_rotation(got, want, 1e-9), (got, want)


def test_orthonormalize_says_how_far_it_moved():
    # The opt-in "projects ... and says how far it moved it"; the API's channel for
    # saying so is a warning carrying |M - R| (Frobenius).
    moved = float(np.linalg.norm(PAPER_MATRIX - polar(PAPER_MATRIX)))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        ot.parse_orientation(PAPER_TEXT, name='goal', orthonormalize=True)
    texts = [str(w.message) for w in caught]
    assert any(any(abs(n - moved) < 0.01 for n in numbers_in(t)) for t in texts), (
        f'no report of the distance {moved:.3f} moved; warnings: {texts}')


def test_orthonormalize_still_refuses_reflections():
    for text in ('matrix(1, 0, 0, 0, 1, 0, 0, 0, -1)', 'matrix(0, 0, 0, 0, 0, 0, 0, 0, 0)'):
        with pytest.raises(ot.OrientationError, match='^goal'):
            ot.parse_orientation(text, name='goal', orthonormalize=True)


@pytest.mark.parametrize('kind', ['foo', 'quaternion_deg', 'euler_ZZX'])
def test_format_refuses_bad_kinds(kind):
    with pytest.raises(ot.OrientationError):
        ot.format_orientation(np.array([0.0, 0.0, 0.0, 1.0]), kind)
