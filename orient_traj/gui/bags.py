"""
The Bags view: the bags under one directory, each opened as ``info`` and ``plot`` read it.

A bag is named by its path inside that directory; a name that leads outside it (``..``,
an absolute path, a link out of it) is refused before anything is opened. Opening reads the
bag with the same reader, bounds and one-line refusals as ``orient-traj info`` and ``plot``.
"""
import os

import numpy as np

from orient_traj.errors import fail, OrientationError, shown, shown_path
from orient_traj.gui import draw
from orient_traj.gui.design import error_html

ROOT = '/bags'
# The most bags listed, and how deep below the directory they are looked for.
MAX_LISTED = 200
MAX_DEPTH = 3
MAX_RETARGETS_MARKED = 1000


def list_bags(directory):
    """Return the bags below `directory` (folders with metadata.yaml, .mcap files), sorted."""
    found = []
    top = os.path.realpath(directory)
    for folder, subfolders, files in os.walk(top):
        depth = os.path.relpath(folder, top).count(os.sep) + (folder != top)
        if depth >= MAX_DEPTH:
            subfolders.clear()
        subfolders.sort()
        relative = os.path.relpath(folder, top)
        if 'metadata.yaml' in files and folder != top:
            found.append(relative)
            subfolders.clear()
            continue
        found += [os.path.normpath(os.path.join(relative, name)) for name in sorted(files)
                  if name.endswith('.mcap')]
        if len(found) >= MAX_LISTED:
            break
    return sorted(found)[:MAX_LISTED]


def resolve(directory, name):
    """
    Return the real path of the bag `name` inside `directory`.

    Raises
    ------
    OrientationError
        ``bag: must be a path inside DIR: NAME`` for an empty or absolute name, one with
        ``..`` or a NUL, or one whose real path (links followed) is not inside `directory`.

    """
    top = os.path.realpath(directory)
    rule = f'must be a path inside {shown_path(top)}'
    if not name or '\0' in name or os.path.isabs(name) or '..' in name.replace('\\', '/') \
            .split('/'):
        fail('bag', rule, shown(name))
    path = os.path.realpath(os.path.join(top, name))
    if os.path.commonpath([top, path]) != top:
        fail('bag', rule + ' (links followed)', shown(name))
    return path


class BagsView:
    """The Bags view's elements and its scene under ``/bags``."""

    def __init__(self, server, directory):
        self.server = server
        self.directory = os.path.realpath(directory)
        gui = server.gui
        gui.add_markdown(f'Bags under `{_code(shown_path(self.directory))}`')
        listed = list_bags(self.directory)
        self.found = gui.add_dropdown('Bags found', listed or ('(none)',))
        self.refresh = gui.add_button('Refresh')
        self.name = gui.add_text('Bag', listed[0] if listed else '',
                                 hint='a bag directory or .mcap file inside the directory')
        self.error = gui.add_html('', visible=False)
        self.open = gui.add_button('Open')
        self.summary = gui.add_markdown('')
        labels = ('V', '‖ω‖')
        self.charts = [draw.add_chart(server, title, (label,), (draw.AXIS_COLORS[2],),
                                      marks='retarget')
                       for label, title in zip(labels, ('V per sample', '‖ω‖ (rad/s)'))]
        self.info = gui.add_markdown('')
        self.root = server.scene.add_frame(ROOT, show_axes=False, visible=False)
        self.opened = None
        self.found.on_update(lambda _: self._pick())
        self.refresh.on_click(lambda _: self._refresh())
        self.open.on_click(lambda _: self.open_bag(self.name.value))

    def _pick(self):
        if self.found.value != '(none)':
            self.name.value = self.found.value

    def _refresh(self):
        listed = list_bags(self.directory)
        self.found.options = listed or ('(none)',)

    def open_bag(self, name):
        """Open the bag `name` (inside the directory); show it, or its one-line refusal."""
        from orient_traj.bag.info import info
        from orient_traj.bag.reader import BagReader
        from orient_traj.bag.recorder import retarget_times
        from orient_traj.series import load_series

        try:
            path = resolve(self.directory, str(name))
            series = load_series(path)
            text = info(path)
            marks, _, problems = retarget_times(BagReader(path), series.t)
            marks = marks[:MAX_RETARGETS_MARKED]
        except OrientationError as err:
            return self._refuse(str(err))
        except Exception as err:  # noqa: B902 - a hostile bag gets its line; the page lives on
            return self._refuse(f'bag: cannot be read: {type(err).__name__}: {err}')
        self.opened = (name, series, marks)
        self.error.visible = False
        t = series.t
        rate = (len(t) - 1) / t[-1] if t[-1] > 0 else float('nan')
        steps = np.diff(t)
        lines = [f'**{_code(str(name))}** — {len(t):,} samples over {t[-1]:.3f} s: '
                 f'{rate:.2f} Hz mean, steps {steps.min() * 1e3:.3f}–{steps.max() * 1e3:.3f} ms; '
                 f'{len(marks)} retargets marked']
        lines += [f'- not marked: {_code(p)}' for p in problems[:5]]
        with self.server.atomic():
            self.summary.content = '\n'.join(lines)
            self.info.content = f'```text\n{text}\n```'
            draw.add_traces(self.server, f'{ROOT}/trace', [draw.trace_points(series.quaternions)])
            draw.add_frame(self.server, f'{ROOT}/last', series.quaternions[-1], radius=0.02)
            grid = draw.time_grid(t[-1])
            omega = np.linalg.norm(series.angular_velocity, axis=1)
            for chart, values in zip(self.charts, (series.speed, omega)):
                column = draw.on_grid(grid, t, values)
                chart.data = draw.with_marks(grid, [column], marks)
        return None

    def _refuse(self, message):
        self.error.content = error_html(message)
        self.error.visible = True
        return message

    def set_visible(self, visible):
        """Show or hide the view's scene."""
        self.root.visible = visible


def _code(text):
    return text.replace('`', "'")
