"""
Every method on one case: the metrics rows, their Markdown and csv tables, the figures.

:func:`compare_case` plans each of ``METHODS`` between the same orientations and writes
``compare.png``, ``angular_rates.png``, ``metrics.md`` and ``metrics.csv``.
"""
import math
import os

from orient_traj import plot
from orient_traj.errors import fail, OrientationError
from orient_traj.trajectory import asks_least_time, METHODS, plan, sample_times

METRIC_COLUMNS = ('method', 'path_angle', 'speed_spread', 'max_angular_velocity',
                  'max_angular_acceleration', 'max_angular_jerk', 'orthonormality_defect',
                  'duration')
METRIC_UNITS = {'path_angle': 'rad', 'speed_spread': 'max/min of V over interior samples',
                'max_angular_velocity': 'rad/s', 'max_angular_acceleration': 'rad/s²',
                'max_angular_jerk': 'rad/s³',
                'orthonormality_defect': '‖MᵀM − I‖ (Frobenius) of the raw lin_matrix M',
                'duration': 's (with duration 0 and a rate: each method its own least time)'}
# compare plans and draws every method: the samples of each.
MAX_COMPARE_SAMPLES = 100_000


def metrics_row(method, trajectory):
    """Return one row of the metrics table: ``method``, the metrics and the duration."""
    return {'method': method, **{name: float(trajectory.metrics[name])
                                 for name in METRIC_COLUMNS[1:-1]},
            'duration': float(trajectory.duration)}


def _number(value):
    return 'inf' if math.isinf(value) else f'{value:.6g}'


def markdown_table(rows):
    """Format metrics rows as a Markdown table with the columns of ``METRIC_COLUMNS``."""
    lines = ['| ' + ' | '.join(METRIC_COLUMNS) + ' |',
             '|' + '|'.join([' --- '] + [' ---: '] * (len(METRIC_COLUMNS) - 1)) + '|']
    for row in rows:
        cells = [row['method']] + [_number(row[name]) for name in METRIC_COLUMNS[1:]]
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def _csv_table(rows):
    lines = [','.join(METRIC_COLUMNS)]
    lines += [','.join([row['method']] + [repr(row[name]) for name in METRIC_COLUMNS[1:]])
              for row in rows]
    return '\n'.join(lines) + '\n'


def _case_text(start, goal, trajectories, plan_kwargs):
    via = plan_kwargs.get('waypoints')
    via = () if via is None else via
    parts = [f'start {start}'] + [f'via {w}' for w in via] + [f'goal {goal}']
    first = trajectories[0]
    if all(len(tr) == len(first) for tr in trajectories):
        timing = f'{len(first)} samples over {first.duration:g} s'
    else:
        # Least time: each method takes its own duration (the table's duration column).
        timing = f'each method in its least time at {first.rate:g} Hz'
    return ' → '.join(str(p) for p in parts) + f'; {timing}, profile {first.profile}'


def _check_count(count, method=None):
    if count > MAX_COMPARE_SAMPLES:
        fail('samples', f'compare draws every method, so at most {MAX_COMPARE_SAMPLES} '
             'samples each', f'{method} in its least time: {count}' if method else str(count))


def compare_case(start, goal, output_dir, *, progress=None, **plan_kwargs):
    """
    Plan every method of ``METHODS`` on one case; write figures and the metrics table.

    Parameters
    ----------
    start, goal : str or array_like, shape (4,)
        As for :func:`orient_traj.plan`.
    output_dir : str
        Created if needed; receives ``compare.png`` (sphere traces and V side by side),
        ``angular_rates.png`` (|ω|, |α| and |j| over time), ``metrics.md`` and
        ``metrics.csv``.
    progress : callable, optional, keyword-only
        Called with a short line (``'planned lerp (3/6)'``) as the work goes on.
    **plan_kwargs
        Keyword arguments of :func:`orient_traj.plan` other than ``method``; without
        ``samples``, ``duration`` and ``rate``: 100 samples.

    Returns
    -------
    dict
        ``trajectories`` (method → Trajectory), ``rows`` (list of dicts, one per method,
        keys ``METRIC_COLUMNS``: the metrics and the duration), ``table`` (the Markdown
        table) and ``files`` (file name → path: ``compare.png``, ``angular_rates.png``,
        ``metrics.md``, ``metrics.csv``).

    Raises
    ------
    OrientationError
        Bad start, goal or options (from :func:`orient_traj.plan`), or more than
        ``MAX_COMPARE_SAMPLES`` samples per method (refused before planning, or a least
        time's once it is planned); also
        :class:`~orient_traj.plot.MatplotlibMissing`, before anything is planned.
    OSError
        ``output_dir`` exists and is not a directory, or a file cannot be written.

    """
    say = progress or (lambda line: None)
    plot.require_matplotlib()
    if all(plan_kwargs.get(k) is None for k in ('samples', 'duration', 'rate')):
        plan_kwargs['samples'] = 100
    # The least time is known only once planned: each plan's count is checked then.
    least = asks_least_time(plan_kwargs.get('duration'), plan_kwargs.get('rate'), plan_kwargs)
    try:
        count = 0 if least else len(sample_times(plan_kwargs.get('samples'),
                                                 plan_kwargs.get('duration'),
                                                 plan_kwargs.get('rate'))[0])
    except OrientationError:
        count = 0  # plan says what is wrong, in its order
    _check_count(count)
    if os.path.exists(output_dir) and not os.path.isdir(output_dir):
        raise FileExistsError(f'{output_dir}: exists and is not a directory')
    trajectories = {}
    for n, method in enumerate(METHODS, start=1):
        trajectories[method] = plan(start, goal, method=method, **plan_kwargs)
        _check_count(len(trajectories[method]), method)
        # Said after the work, so that bad input fails before any progress line.
        say(f'planned {method} ({n}/{len(METHODS)})')
    rows = [metrics_row(method, traj) for method, traj in trajectories.items()]
    table = markdown_table(rows)
    case = _case_text(start, goal, list(trajectories.values()), plan_kwargs)

    os.makedirs(output_dir, exist_ok=True)
    files = {name: os.path.join(output_dir, name) for name in
             ('compare.png', 'angular_rates.png', 'metrics.md', 'metrics.csv')}
    names = list(trajectories)
    trajs = list(trajectories.values())
    say('drawing compare.png')
    plot.compare_traces(names, [tr.quaternions for tr in trajs], [tr.speed for tr in trajs],
                        files['compare.png'], title=f'Methods compared\n{case}')
    say('drawing angular_rates.png')
    plot.compare_rates(names, [tr.t for tr in trajs], [tr.angular_velocity for tr in trajs],
                       files['angular_rates.png'],
                       angular_accelerations=[tr.angular_acceleration for tr in trajs],
                       angular_jerks=[tr.angular_jerk for tr in trajs],
                       title=f'|ω|, |α| and |j| (parent frame, analytic)\n{case}')
    units = '\n'.join(f'- `{name}`: {unit}' for name, unit in METRIC_UNITS.items())
    with open(files['metrics.md'], 'w', encoding='utf-8') as stream:
        stream.write(f'# orient-traj compare\n\n{case}\n\n{table}\n\nUnits:\n{units}\n')
    with open(files['metrics.csv'], 'w', encoding='utf-8') as stream:
        stream.write(_csv_table(rows))
    return {'trajectories': trajectories, 'rows': rows, 'table': table, 'files': files}
