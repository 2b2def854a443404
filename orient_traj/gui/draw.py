"""
What the three views draw alike: the unit sphere, axis-tip traces, frames, and time plots.

Traces and plots are decimated to what the page can draw at once (:data:`MOST_TRACE_POINTS`,
:data:`MOST_PLOT_POINTS`): the arrays behind them stay whole.
"""
import numpy as np

from orient_traj.plot import axis_tips

# One colour per method, as the page lists them (matplotlib's tab10, as the PNG figures).
METHOD_COLORS = {'lin_euler': (255, 127, 14), 'lin_matrix': (148, 103, 189),
                 'lerp': (23, 190, 207), 'slerp': (44, 160, 44), 'squad': (214, 39, 40),
                 'spline': (140, 86, 75)}
AXIS_COLORS = ((214, 39, 40), (44, 160, 44), (31, 119, 180))
SPHERE_COLOR = (170, 170, 170)
MOST_TRACE_POINTS = 400
MOST_PLOT_POINTS = 250
CURSOR_COLOR = 'rgba(0, 0, 0, 0.6)'
# The scale of the marks' vertical lines: fixed, so that their NaN gaps never reach the
# range uPlot computes from the data (a series starting with NaN leaves it NaN: no chart).
MARKS_SCALE = 'marks'


def decimated(count, most):
    """Return at most `most` indices into `count` samples, first and last included."""
    if count <= most:
        return np.arange(count)
    return np.unique(np.linspace(0, count - 1, most).round().astype(int))


def wxyz(q):
    """Return x, y, z, w quaternion(s) as viser's w, x, y, z."""
    return np.roll(np.asarray(q, dtype=float), 1, axis=-1)


def trace_points(quaternions, color=None, most=MOST_TRACE_POINTS):
    """
    Return the points and colours of the three axis-tip traces of `quaternions`.

    Each trace has `most` points: the samples' tips decimated, or (fewer samples) the chords
    between them filled in and put back on the sphere, so that a trace reads as a line.

    Returns
    -------
    points : ndarray, shape (3 * most, 3), float32
        The x, y and z axes' tips, in that order.
    colors : ndarray, shape (3 * most, 3), uint8
        Each axis's colour (or `color` for all three, its y and z a little darker).

    """
    q = np.asarray(quaternions, dtype=float)
    q = q[decimated(len(q), most)]
    tips = axis_tips(q)
    if len(q) < most:
        at = np.linspace(0, len(q) - 1, most)
        index = np.arange(len(q))
        tips = np.stack([np.stack([np.interp(at, index, tip[:, k]) for k in range(3)], axis=1)
                         for tip in tips])
        tips /= np.maximum(np.linalg.norm(tips, axis=2, keepdims=True), 1e-12)
    count = tips.shape[1]
    colors = np.empty((3, count, 3))
    for k in range(3):
        base = np.array(AXIS_COLORS[k] if color is None else color, dtype=float)
        colors[k] = base if color is None else base * (1 - 0.18 * k)
    return (tips.reshape(-1, 3).astype(np.float32),
            np.clip(colors.reshape(-1, 3), 0, 255).astype(np.uint8))


def add_traces(server, name, clouds, size=0.008):
    """Add (or replace) one point cloud of several ``(points, colors)`` traces."""
    points = np.concatenate([p for p, _ in clouds]) if clouds else np.zeros((1, 3), np.float32)
    colors = np.concatenate([c for _, c in clouds]) if clouds else np.zeros((1, 3), np.uint8)
    return server.scene.add_point_cloud(name, points, colors, point_size=size,
                                        point_shape='circle', precision='float32',
                                        point_shading='flat')


def add_sphere(server, name='/sphere'):
    """Add the unit sphere: a wire of parallels and meridians."""
    lines = []
    u = np.linspace(0, 2 * np.pi, 73)
    for lat in np.radians(np.arange(-60, 61, 30)):
        ring = np.stack([np.cos(lat) * np.cos(u), np.cos(lat) * np.sin(u),
                         np.full_like(u, np.sin(lat))], axis=1)
        lines.append(np.stack([ring[:-1], ring[1:]], axis=1))
    v = np.linspace(-np.pi / 2, np.pi / 2, 37)
    for lon in np.radians(np.arange(0, 180, 30)):
        arc = np.stack([np.cos(v) * np.cos(lon), np.cos(v) * np.sin(lon), np.sin(v)], axis=1)
        full = np.concatenate([arc, (arc * [-1, -1, 1])[::-1][1:]])
        lines.append(np.stack([full[:-1], full[1:]], axis=1))
    points = np.concatenate(lines).astype(np.float32)
    server.scene.add_line_segments(f'{name}/wire', points, SPHERE_COLOR, thickness=1.0,
                                   thickness_units='screen')


def add_frame(server, name, q, length=1.0, radius=0.015, visible=True):
    """Add (or replace) a frame at the origin turned by `q` (x, y, z, w)."""
    return server.scene.add_frame(name, wxyz=wxyz(q), axes_length=length, axes_radius=radius,
                                  origin_radius=radius * 1.5, visible=visible)


def time_grid(duration, most=MOST_PLOT_POINTS):
    """Return the common time axis of a plot of several series over [0, `duration`]."""
    return np.linspace(0.0, max(float(duration), 1e-9), most)


def on_grid(grid, t, values):
    """Return `values` at `t` resampled on `grid` (NaN past the end of `t`)."""
    out = np.interp(grid, t, values)
    out[grid > t[-1] + 1e-12] = np.nan
    return out


def with_marks(grid, columns, marks):
    """
    Return the data of a uPlot chart of `columns` on `grid` with vertical lines at `marks`.

    uPlot draws every series on one x axis: each mark is two extra x values just after it,
    where the last series (on a scale of its own, 0 to 1) goes from bottom to top, NaN
    elsewhere so that the lines stay apart; every other series is interpolated there (NaN
    past its last finite value). x stays strictly increasing, as uPlot needs.
    """
    marks = np.sort(np.clip(np.asarray(marks, dtype=float).ravel(), grid[0], grid[-1]))
    span = max(float(grid[-1] - grid[0]), 1e-9)
    x = np.concatenate([grid, marks + span * 1e-9, marks + span * 2e-9])
    order = np.argsort(x, kind='stable')
    x = np.maximum.accumulate(x[order])
    x += np.arange(len(x)) * span * 1e-12
    data = [x]
    for column in columns:
        finite = np.flatnonzero(np.isfinite(column))
        values = np.interp(x, grid, np.nan_to_num(column, nan=0.0))
        values[x > (grid[finite[-1]] if len(finite) else -np.inf) + span * 1e-6] = np.nan
        data.append(values)
    line = np.full(len(x), np.nan)
    line[order >= len(grid)] = 0.0
    line[order >= len(grid) + len(marks)] = 1.0
    data.append(line)
    return tuple(np.asarray(d, dtype=np.float64) for d in data)


def with_cursor(grid, columns, cursor_t):
    """Return the data of a uPlot chart of `columns` with a cursor line at `cursor_t`."""
    return with_marks(grid, columns, [cursor_t])


def plot_series(labels, colors, marks='cursor'):
    """Return the uPlot series of a chart: time, one per label, then the marks' lines."""
    series = [{'label': 't (s)'}]
    series += [{'label': label, 'stroke': 'rgb({}, {}, {})'.format(*color), 'width': 1.5,
                'points': {'show': False}} for label, color in zip(labels, colors)]
    series.append({'label': marks, 'stroke': CURSOR_COLOR, 'width': 1, 'scale': MARKS_SCALE,
                   'points': {'show': False}})
    return tuple(series)


def add_chart(server, title, labels, colors, marks='cursor', height=150):
    """Add an empty time chart with a series of marks (filled by ``handle.data = ...``)."""
    grid = time_grid(1.0, 2)
    data = with_marks(grid, [np.zeros(2)] * len(labels), [])
    return server.gui.add_uplot(data=data, series=plot_series(labels, colors, marks),
                                title=title, height=height,
                                scales={'x': {'time': False},
                                        MARKS_SCALE: {'auto': False, 'range': [0.0, 1.0]}})
