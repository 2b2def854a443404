"""
The paper's figures as PNG files, drawn headless from plain arrays (matplotlib on use).

Without matplotlib, drawing raises :class:`MatplotlibMissing`, whose one line says what to
install; :func:`require_matplotlib` says so before any work.
"""
import importlib.util
import io
import os

import numpy as np

from orient_traj.errors import brief, fail, OrientationError, real_array
from orient_traj.files import new_file_mode, replace_bytes
from orient_traj.rotations.kinds import from_quaternion

AXIS_COLORS = ('tab:red', 'tab:green', 'tab:blue')
AXIS_NAMES = ('x', 'y', 'z')
# Distinct dashes, so that components which coincide (ωx = ωy on Table 1) stay visible.
AXIS_STYLES = ('-', '--', '-.')
SERIES_COLORS = ('tab:orange', 'tab:purple', 'tab:cyan', 'tab:green', 'tab:red', 'tab:brown',
                 'tab:pink', 'tab:olive', 'tab:blue', 'tab:gray')
# Each curve its own dashes too: coinciding curves (slerp and squad) both stay visible.
SERIES_STYLES = ('-', '--', '-.', (0, (6, 2)), ':', (0, (4, 1, 1, 1, 1, 1)))
V_LABEL = 'V (chord between unit quaternions)'
DPI = 100
# A title longer than this is cut (laying out a long one takes minutes).
MAX_TITLE = 1000
# The most instants moving_frame draws (each a 3-D panel of its own, 3.2 inches wide).
MAX_INSTANTS = 100
#: What ``plot_series`` writes, in this order.
PLOT_FILES = ('sphere.png', 'speed.png', 'rates.png', 'frames.png')
#: The legend entry of the lines that mark where a run was retargeted to a new plan.
RETARGET_LABEL = 'retarget'
MATPLOTLIB_MISSING = ('matplotlib is not installed: pip install matplotlib (or apt install '
                      'python3-matplotlib)')


class MatplotlibMissing(OrientationError):
    """matplotlib cannot be imported, so no figure can be drawn; the message says the fix."""


def require_matplotlib():
    """
    Refuse to go on without matplotlib, before any work that would end in a figure.

    matplotlib is looked up, not imported (importing it is left to the first figure).

    Raises
    ------
    MatplotlibMissing
        matplotlib is not installed (or its import is refused).

    """
    try:
        found = importlib.util.find_spec('matplotlib') is not None
    except ImportError:
        found = False
    if not found:
        raise MatplotlibMissing(MATPLOTLIB_MISSING)


def _figure(width, height):
    """Return a matplotlib Figure bound to no GUI and no pyplot state (headless)."""
    try:
        from matplotlib.figure import Figure
    except ImportError as err:
        raise MatplotlibMissing(MATPLOTLIB_MISSING) from err
    return Figure(figsize=(width, height), dpi=DPI, layout='constrained')


def _wrap(title, width_inches):
    """Wrap each line of a title to what fits across the figure; cut one that is too long."""
    import textwrap
    title = str(title)
    if len(title) > MAX_TITLE:
        title = title[:MAX_TITLE - 1] + '…'
    width = max(int(width_inches * 11), 30)
    return '\n'.join(textwrap.fill(line, width) for line in title.split('\n'))


def _title(target, text, **kwargs):
    """Set a title of an axes (or a figure's suptitle) as plain text: ``$`` is a dollar."""
    if hasattr(target, 'suptitle'):
        return target.suptitle(text, parse_math=False, **kwargs)
    return target.set_title(text, parse_math=False, **kwargs)


def _plain_legend(legend):
    """Show a legend's labels and title as plain text (names may come from files)."""
    for text in legend.get_texts() + [legend.get_title()]:
        text.set_parse_math(False)
    return legend


def _mark_retargets(ax, positions):
    """Draw a thin dashed vertical line at each x of `positions` (none: nothing), one label."""
    if positions is None or not len(positions):
        return None
    # One collection however many: its segments span the panel's height (axes fraction), so
    # they neither add a legend entry each nor move the y limits.
    return ax.vlines(positions, 0, 1, transform=ax.get_xaxis_transform(), colors='0.35',
                     linestyles='--', linewidths=0.8, label=RETARGET_LABEL, zorder=1.5)


def _positions(name, values):
    """Return retarget positions as a finite float array of shape (M,) (None: no marks)."""
    if values is None:
        return None
    a = real_array(values, name, 'must be a list of numbers')
    if a.ndim != 1:
        fail(name, 'must be a list of numbers', f'shape {a.shape}')
    if not np.isfinite(a).all():
        fail(name, 'must be finite', f'{np.count_nonzero(~np.isfinite(a))} NaN/inf values')
    return a


def check_arrays(t, quaternions, angular_velocity, angular_acceleration, speed,
                 angular_jerk=None):
    """
    Check what the figures of one trajectory draw, before any is drawn.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times, s.
    quaternions : array_like, shape (N, 4)
        Unit quaternions x, y, z, w.
    angular_velocity, angular_acceleration : array_like, shape (N, 3)
        ω (rad/s) and α (rad/s²).
    speed : array_like, shape (N,)
        V per sample.
    angular_jerk : array_like, shape (N, 3), optional
        j (rad/s³), where it is drawn.

    Raises
    ------
    OrientationError
        An array of the wrong shape, with values that are not finite, or of another length.

    """
    arrays = [_array('t', t, 0), _array('quaternions', quaternions, 4),
              _array('angular_velocity', angular_velocity, 3),
              _array('angular_acceleration', angular_acceleration, 3),
              _array('speed', speed, 0)]
    if angular_jerk is not None:
        arrays.append(_array('angular_jerk', angular_jerk, 3))
    lengths = [len(a) for a in arrays]
    if len(set(lengths)) > 1:
        fail('check_arrays', 't, quaternions, angular_velocity, angular_acceleration, speed '
             '(and angular_jerk) must have as many rows', ', '.join(map(str, lengths)))


def _save(fig, path):
    if not isinstance(path, (str, bytes, os.PathLike)):
        fail('path', 'must be the name of a PNG file to write', brief(path))
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    # Drawn in memory, then a new file renamed over `path`: a link planted there is replaced,
    # never written through.
    figure = io.BytesIO()
    fig.savefig(figure, format='png')
    replace_bytes(os.fsdecode(path), figure.getvalue(), new_file_mode())
    return path


def _array(name, value, width):
    """Return ``value`` as a finite float array of shape (N, width) (or (N,) if width is 0)."""
    shape = (None,) if width == 0 else (None, width)
    a = real_array(value, name, f'must be an array of real numbers of shape {shape}')
    if a.ndim != len(shape) or (width and a.shape[1] != width) or len(a) < 1:
        fail(name, f'must be an array of shape {shape} with at least one row',
             f'shape {a.shape}')
    if not np.isfinite(a).all():
        fail(name, 'must be finite', f'{np.count_nonzero(~np.isfinite(a))} NaN/inf values')
    return a


def axis_tips(quaternions):
    """
    Compute where the rotated x, y and z axes point.

    Parameters
    ----------
    quaternions : array_like, shape (N, 4)
        Unit quaternions x, y, z, w.

    Returns
    -------
    ndarray, shape (3, N, 3)
        ``tips[k, i]`` is R(q_i)·e_k, a point on the unit sphere.

    """
    q = _array('quaternions', quaternions, 4)
    matrices = from_quaternion(q, 'matrix').reshape(-1, 3, 3)
    return np.moveaxis(matrices, 2, 0)


def _wire_sphere(ax, *, alpha=0.4):
    u = np.linspace(0, 2 * np.pi, 25)
    v = np.linspace(0, np.pi, 13)
    ax.plot_wireframe(np.outer(np.cos(u), np.sin(v)), np.outer(np.sin(u), np.sin(v)),
                      np.outer(np.ones_like(u), np.cos(v)), color='0.45', linewidth=0.5,
                      alpha=alpha)
    ax.set_xlim(-1.05, 1.05)
    ax.set_ylim(-1.05, 1.05)
    ax.set_zlim(-1.05, 1.05)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel('x')
    ax.set_ylabel('y')
    ax.set_zlabel('z')


def _draw_traces(ax, tips, *, legend=True):
    for k, (color, name) in enumerate(zip(AXIS_COLORS, AXIS_NAMES)):
        path = tips[k]
        ax.plot(path[:, 0], path[:, 1], path[:, 2], color=color, linewidth=1.8,
                marker='.', markersize=3, label=f"{name}' axis tip")
        ax.scatter(*path[0], color=color, marker='o', s=36, edgecolors='k')
        ax.scatter(*path[-1], color=color, marker='s', s=36, edgecolors='k')
    if legend:
        _plain_legend(ax.legend(loc='upper left', fontsize='small', title='○ start  □ goal',
                                title_fontsize='small'))


def sphere_trace(quaternions, path, *, title='Unit-sphere trace'):
    """
    Draw the traces of the rotated axis tips on a wireframe unit sphere (paper figs 6, 8, 10).

    Parameters
    ----------
    quaternions : array_like, shape (N, 4)
        The trajectory, unit quaternions x, y, z, w.
    path : str
        The PNG file to write (its directory is created).
    title : str, keyword-only
        The figure's title.

    Returns
    -------
    str
        ``path``.

    """
    tips = axis_tips(quaternions)
    fig = _figure(7, 6.5)
    ax = fig.add_subplot(projection='3d')
    _wire_sphere(ax)
    _draw_traces(ax, tips)
    _title(ax, _wrap(f'{title}\nrotated axes R(q)·e on the unit sphere (unitless), '
                     f'{tips.shape[1]} samples', 7))
    return _save(fig, path)


def speed_profile(speed, path, *, title='Speed V per sample', retargets=None):
    """
    Plot the paper's V per sample (paper figs 4, 5, 9, 11).

    Parameters
    ----------
    speed : array_like, shape (N,)
        V of each sample: the mean chordal distance to its neighbours.
    path : str
        The PNG file to write.
    title : str, keyword-only
        The figure's title.
    retargets : array_like, shape (M,), optional, keyword-only
        Where the run was retargeted, as (fractional) sample indexes: a dashed line each.

    Returns
    -------
    str
        ``path``.

    """
    v = _array('speed', speed, 0)
    marks = _positions('retargets', retargets)
    fig = _figure(8, 4.5)
    ax = fig.add_subplot()
    ax.plot(np.arange(len(v)), v, '.-', color='tab:blue', linewidth=1.2)
    _speed_axes(ax, v)
    if _mark_retargets(ax, marks) is not None:
        ax.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize='small')
    inner = v[1:-1] if len(v) > 2 else v
    spread = inner.max() / inner.min() if inner.min() > 0 else float('inf')
    _title(ax, _wrap(f'{title}\nV(q_i) = (‖q_i − q_(i−1)‖ + ‖q_i − q_(i+1)‖) / 2, '
                     f'max/min over interior samples = {spread:.4g}', 8))
    return _save(fig, path)


def _speed_axes(ax, v, top=None):
    # From zero, so that a constant speed looks constant instead of magnifying rounding.
    top = float(np.max(v)) if top is None else top
    ax.set_ylim(0, 1.15 * top if top > 0 else 1.0)
    ax.set_xlabel('sample i')
    ax.set_ylabel(V_LABEL)
    ax.grid(True, alpha=0.3)


def angular_rates(t, angular_velocity, angular_acceleration, path, *,
                  title='Angular velocity and acceleration', alpha_note=None,
                  angular_jerk=None, retargets=None):
    """
    Plot the components and norms of ω and α (and j if given) over time (parent frame).

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times, s.
    angular_velocity : array_like, shape (N, 3)
        ω, rad/s.
    angular_acceleration : array_like, shape (N, 3)
        α, rad/s².
    path : str
        The PNG file to write.
    title : str, keyword-only
        The figure's title.
    alpha_note : str, optional, keyword-only
        How α was obtained when it is not the planner's analytic value (shown on its panel).
    angular_jerk : array_like, shape (N, 3), optional, keyword-only
        j = dα/dt, rad/s³; adds a third panel.
    retargets : array_like, shape (M,), optional, keyword-only
        When the run was retargeted, s on the axis of `t`: a dashed line each on every panel.

    Returns
    -------
    str
        ``path``.

    """
    t = _array('t', t, 0)
    panels = [(_array('angular_velocity', angular_velocity, 3), 'ω', 'rad/s'),
              (_array('angular_acceleration', angular_acceleration, 3), 'α', 'rad/s²')]
    if angular_jerk is not None:
        panels.append((_array('angular_jerk', angular_jerk, 3), 'j', 'rad/s³'))
    if any(len(values) != len(t) for values, _, _ in panels):
        fail('angular_rates', 't, angular_velocity and angular_acceleration (and '
             'angular_jerk) must have as many rows',
             ', '.join(str(len(a)) for a in [t] + [values for values, _, _ in panels]))
    marks = _positions('retargets', retargets)
    fig = _figure(9, 6.5 if len(panels) == 2 else 9.0)
    axes = fig.subplots(len(panels), 1, sharex=True)
    for ax, (values, symbol, unit) in zip(axes, panels):
        for k, (color, name) in enumerate(zip(AXIS_COLORS, AXIS_NAMES)):
            ax.plot(t, values[:, k], color=color, linestyle=AXIS_STYLES[k], linewidth=1.4,
                    label=f'{symbol}{name}')
        ax.plot(t, np.linalg.norm(values, axis=1), color='k', linewidth=2.0,
                label=f'|{symbol}|')
        _mark_retargets(ax, marks)
        ax.set_ylabel(f'{symbol} ({unit})')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize='small')
    _title(axes[0], 'ω, parent frame')
    _title(axes[1], _wrap('α, parent frame' + (f' — {alpha_note}' if alpha_note else ''), 9))
    if len(panels) == 3:
        _title(axes[2], 'j = dα/dt, parent frame')
    axes[-1].set_xlabel('t (s)')
    _title(fig, _wrap(title, 9))
    return _save(fig, path)


def moving_frame(t, quaternions, path, *, instants=5, title='Moving frame'):
    """
    Draw the body frame at a few instants beside the fixed frame (paper figs 1, 3, 12).

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times, s.
    quaternions : array_like, shape (N, 4)
        Unit quaternions x, y, z, w.
    path : str
        The PNG file to write.
    instants : int, keyword-only
        How many evenly spaced samples to draw, the first and the last included: 1 to
        ``MAX_INSTANTS`` (100).
    title : str, keyword-only
        The figure's title.

    Returns
    -------
    str
        ``path``.

    """
    t = _array('t', t, 0)
    tips = axis_tips(quaternions)
    if len(t) != tips.shape[1]:
        fail('moving_frame', 't and quaternions must have as many rows',
             f'{len(t)} and {tips.shape[1]}')
    whole = not isinstance(instants, bool) and isinstance(
        instants, (int, float, np.integer, np.floating)) and float(instants).is_integer()
    if not (whole and 1 <= instants <= MAX_INSTANTS):
        fail('instants', f'must be a whole number from 1 to {MAX_INSTANTS}', brief(instants))
    count = min(int(instants), len(t))
    picks = np.unique(np.round(np.linspace(0, len(t) - 1, count)).astype(int))
    fig = _figure(3.2 * len(picks), 3.9)
    for n, i in enumerate(picks):
        ax = fig.add_subplot(1, len(picks), n + 1, projection='3d')
        _wire_sphere(ax, alpha=0.2)
        for k, (color, name) in enumerate(zip(AXIS_COLORS, AXIS_NAMES)):
            fixed = np.eye(3)[k]
            ax.plot(*np.stack([np.zeros(3), fixed]).T, color=color, linestyle=':',
                    linewidth=1.0, alpha=0.6)
            tip = tips[k, i]
            ax.quiver(0, 0, 0, *tip, color=color, linewidth=2.2, arrow_length_ratio=0.15)
            ax.text(*(1.12 * tip), f"{name}'", color=color, fontsize='small')
            # The tip's path so far: where this axis has been.
            ax.plot(*tips[k, :i + 1].T, color=color, linewidth=0.8, alpha=0.5)
        ax.set_title(f't = {t[i]:.3g} s (sample {i})', fontsize='medium')
    _title(fig, _wrap(f'{title}\ndotted: fixed frame x, y, z; arrows: rotated frame; '
                      'thin lines: axis tips so far', 3.2 * len(picks)))
    return _save(fig, path)


def compare_traces(names, quaternions, speeds, path, *, title='Methods compared'):
    """
    Draw several trajectories side by side: sphere traces above, V per sample below.

    Parameters
    ----------
    names : sequence of str
        One label per trajectory.
    quaternions : sequence of array_like, each shape (N_j, 4)
        The trajectories, unit quaternions x, y, z, w.
    speeds : sequence of array_like, each shape (N_j,)
        V of each trajectory.
    path : str
        The PNG file to write.
    title : str, keyword-only
        The figure's title.

    Returns
    -------
    str
        ``path``.

    """
    names = list(names)
    if not len(names) == len(quaternions) == len(speeds) or not names:
        fail('compare_traces', 'needs as many names, quaternion arrays and speed arrays, '
             'at least one', f'{len(names)}, {len(quaternions)}, {len(speeds)}')
    tips = [axis_tips(q) for q in quaternions]
    speeds = [_array(f'speeds[{j}]', v, 0) for j, v in enumerate(speeds)]
    top = max(float(v.max()) for v in speeds)
    columns = len(names)
    fig = _figure(3.4 * columns, 7.2)
    for j, name in enumerate(names):
        ax = fig.add_subplot(2, columns, j + 1, projection='3d')
        _wire_sphere(ax, alpha=0.25)
        _draw_traces(ax, tips[j], legend=False)
        _title(ax, _wrap(name, 3.4))
        ax = fig.add_subplot(2, columns, columns + j + 1)
        v = speeds[j]
        ax.plot(np.arange(len(v)), v, '.-', color='tab:blue', linewidth=1.0, markersize=3)
        _speed_axes(ax, v, top)
        if j:
            ax.set_ylabel('')
        inner = v[1:-1] if len(v) > 2 else v
        spread = inner.max() / inner.min() if inner.min() > 0 else float('inf')
        _title(ax, _wrap(f'{name}: V max/min = {spread:.3g}', 3.4), fontsize='medium')
    handles, labels = fig.axes[0].get_legend_handles_labels()
    _plain_legend(fig.legend(handles, labels, loc='outside lower center', ncols=3,
                             fontsize='small', title='○ start  □ goal', title_fontsize='small'))
    _title(fig, _wrap(f'{title}\nabove: rotated axis tips on the unit sphere (unitless); '
                      'below: speed V per sample, same scale', 3.4 * columns))
    return _save(fig, path)


def compare_rates(names, times, angular_velocities, path, *, angular_accelerations=None,
                  angular_jerks=None, title='Angular velocity norms'):
    """
    Plot |ω| (and |α|, |j| if given) of several trajectories over time, one curve each.

    Parameters
    ----------
    names : sequence of str
        One label per trajectory.
    times : sequence of array_like, each shape (N_j,)
        Sample times, s.
    angular_velocities : sequence of array_like, each shape (N_j, 3)
        ω, rad/s.
    path : str
        The PNG file to write.
    angular_accelerations : sequence of array_like, each shape (N_j, 3), keyword-only
        α, rad/s²; adds a panel.
    angular_jerks : sequence of array_like, each shape (N_j, 3), keyword-only
        j, rad/s³; adds a panel (the last).
    title : str, keyword-only
        The figure's title.

    Returns
    -------
    str
        ``path``.

    """
    names = list(names)
    panels = [('ω', 'rad/s', angular_velocities)]
    if angular_accelerations is not None:
        panels.append(('α', 'rad/s²', angular_accelerations))
    if angular_jerks is not None:
        panels.append(('j', 'rad/s³', angular_jerks))
    if not names or any(len(values) != len(names) for _, _, values in panels) \
            or len(times) != len(names):
        fail('compare_rates', 'needs one time, ω (and α, j) array per name',
             f'{len(names)} names, {len(times)} time arrays')
    fig = _figure(9, 3.4 * len(panels) + 0.6)
    axes = np.atleast_1d(fig.subplots(len(panels), 1, sharex=True))
    for ax, (symbol, unit, values) in zip(axes, panels):
        for j, name in enumerate(names):
            t = _array(f'times[{j}]', times[j], 0)
            a = _array(f'{symbol}[{j}]', values[j], 3)
            if len(a) != len(t):
                fail(f'{symbol}[{j}]', f'must have as many rows as times[{j}]',
                     f'{len(a)} and {len(t)}')
            ax.plot(t, np.linalg.norm(a, axis=1), color=SERIES_COLORS[j % len(SERIES_COLORS)],
                    linestyle=SERIES_STYLES[j % len(SERIES_STYLES)], linewidth=1.8,
                    label=_wrap(name, 3))
        ax.set_ylabel(f'|{symbol}| ({unit})')
        ax.grid(True, alpha=0.3)
        _plain_legend(ax.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0),
                                fontsize='small'))
    axes[-1].set_xlabel('t (s)')
    _title(fig, _wrap(title, 9))
    return _save(fig, path)


def plot_series(series, output_dir, *, retargets=None):
    """
    Write the figures of one trajectory into ``output_dir``.

    Parameters
    ----------
    series : orient_traj.series.Series
        What to draw (see :func:`orient_traj.series.load_series`).
    output_dir : str
        Created if needed.
    retargets : array_like, shape (M,), optional, keyword-only
        When the run was retargeted, s on the axis of ``series.t`` (within its first and
        last time): a dashed line each on the speed and rate panels, the speed's at the
        sample index interpolated from the time.

    Returns
    -------
    list of str
        The PNG paths: sphere trace, speed V, ω and α (and j when the series carries it),
        moving frame.

    Raises
    ------
    OrientationError
        An array that cannot be drawn, a retarget time outside the series, or
        :class:`MatplotlibMissing` (all before the first figure is written).

    """
    # Every array checked before the first figure: a bad one leaves no figures behind.
    check_arrays(series.t, series.quaternions, series.angular_velocity,
                 series.angular_acceleration, series.speed, series.angular_jerk)
    times = _positions('retargets', retargets)
    t = np.asarray(series.t, dtype=float)
    if times is not None and ((times < t[0]) | (times > t[-1])).any():
        outside = times[(times < t[0]) | (times > t[-1])]
        fail('retargets', f'must lie within the series times [{t[0]:g}, {t[-1]:g}] s',
             f'{len(outside)} outside, the first {float(outside[0])!r}')
    samples = None if times is None else np.interp(times, t, np.arange(len(t)))
    require_matplotlib()
    os.makedirs(output_dir, exist_ok=True)
    paths = [os.path.join(output_dir, name) for name in PLOT_FILES]
    label = series.label
    sphere_trace(series.quaternions, paths[0], title=f'Unit-sphere trace: {label}')
    speed_profile(series.speed, paths[1], title=f'Speed V per sample: {label}',
                  retargets=samples)
    rates = 'Angular velocity, acceleration and jerk' if series.angular_jerk is not None else \
        'Angular velocity and acceleration'
    angular_rates(series.t, series.angular_velocity, series.angular_acceleration, paths[2],
                  title=f'{rates}: {label}', alpha_note=series.alpha_note,
                  angular_jerk=series.angular_jerk, retargets=times)
    moving_frame(series.t, series.quaternions, paths[3], title=f'Moving frame: {label}')
    return paths
