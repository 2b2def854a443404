"""
The Design view: type a case, see every method on the sphere, play the moving frame.

Every change of a field plans the case again on a worker thread of the view (the newest
change wins; the page never waits for a plan). A bad field shows the core's one line beside
it and the last good picture stays.
"""
import html
import threading
import time

import numpy as np

from orient_traj.compare import markdown_table, metrics_row
from orient_traj.gui import draw
from orient_traj.gui.case import (
    command_line, DEFAULT_METHODS, DEFAULTS, FieldError, LABELS, params_yaml, plan_case,
    read_case)
from orient_traj.timing import PROFILES
from orient_traj.trajectory import METHODS

ROOT = '/design'
# Playing: the frame moves this often, the cursors of the plots at most this often.
FRAME_PERIOD_S = 0.05
CURSOR_PERIOD_S = 0.1
CHARTS = (('V', 'V per sample (chord between unit quaternions)'),
          ('‖ω‖', '‖ω‖ (rad/s)'), ('‖α‖', '‖α‖ (rad/s²)'), ('‖j‖', '‖j‖ (rad/s³)'))
ERROR_STYLE = 'color:#b00020;font-size:0.8em;margin:-4px 0 6px 0'


def error_html(message):
    """Return the HTML of a one-line error shown beside a field."""
    return f'<div class="orient-traj-error" style="{ERROR_STYLE}">{html.escape(message)}</div>'


class DesignView:
    """
    The Design view's fields, its scene under ``/design`` and its plots.

    Parameters
    ----------
    server : viser.ViserServer
        The page's server; the view's elements are added where the caller's GUI context is.

    """

    def __init__(self, server):
        self.server = server
        gui = server.gui
        self.fields = {}
        self.errors = {}
        self.methods = {}
        for key in ('start', 'goal', 'waypoints'):
            self.fields[key] = gui.add_text(LABELS[key], DEFAULTS[key],
                                            multiline=key == 'waypoints',
                                            hint='one orientation per line' if
                                            key == 'waypoints' else 'orientation text')
            self.errors[key] = gui.add_html('', visible=False)
        with gui.add_folder(LABELS['methods']):
            for method in METHODS:
                self.methods[method] = gui.add_checkbox(method, method in DEFAULT_METHODS)
        self.errors['methods'] = gui.add_html('', visible=False)
        self.fields['profile'] = gui.add_dropdown(LABELS['profile'], PROFILES,
                                                  initial_value=DEFAULTS['profile'])
        self.errors['profile'] = gui.add_html('', visible=False)
        for key in ('duration', 'rate', 'max_velocity', 'max_acceleration', 'max_jerk',
                    'euler_seq'):
            self.fields[key] = gui.add_text(LABELS[key], DEFAULTS[key])
            self.errors[key] = gui.add_html('', visible=False)
        self.errors[None] = gui.add_html('', visible=False)
        self.status = gui.add_markdown('')
        self.shown = gui.add_dropdown('Method shown', DEFAULT_METHODS,
                                      hint='the moving frame, Copy as and Export')
        self.play = gui.add_button('Play')
        self.time = gui.add_slider('Time', min=0.0, max=1.0, step=0.001, initial_value=0.0)
        self.speed = gui.add_slider('Speed factor', min=0.1, max=4.0, step=0.1,
                                    initial_value=1.0)
        self.charts = [draw.add_chart(server, title, DEFAULT_METHODS,
                                      [draw.METHOD_COLORS[m] for m in DEFAULT_METHODS])
                       for _, title in CHARTS]
        self.metrics = gui.add_markdown('')
        with gui.add_folder('Copy as', expand_by_default=False):
            self.copy_command = gui.add_markdown('')
            self.copy_yaml = gui.add_markdown('')
        self.export_csv = gui.add_button('Export csv')
        self.export_json = gui.add_button('Export json')

        self.plans = {}
        self._keys = []
        self.case = None
        self.drawn = 0
        self._chart_methods = DEFAULT_METHODS
        self._grid, self._columns = None, []
        self._changed = threading.Event()
        self._lock = threading.Lock()
        self._playing = False
        self._cursor_at = 0.0
        self._closed = False
        self.root = server.scene.add_frame(ROOT, show_axes=False)
        self.moving = draw.add_frame(server, f'{ROOT}/moving', (0, 0, 0, 1), radius=0.02)
        for handle in [*self.fields.values(), *self.methods.values()]:
            handle.on_update(lambda _: self._changed.set())
        self.shown.on_update(lambda _: self._show_method())
        self.time.on_update(lambda _: self._seek(self.time.value))
        self.play.on_click(lambda _: self._set_playing(not self._playing))
        self.export_csv.on_click(lambda event: self._export(event.client, 'csv'))
        self.export_json.on_click(lambda event: self._export(event.client, 'json'))
        self._planner = threading.Thread(target=self._plan_loop, name='design-planner',
                                         daemon=True)
        self._player = threading.Thread(target=self._play_loop, name='design-player',
                                        daemon=True)
        self._changed.set()
        self._planner.start()
        self._player.start()

    # The plan: read, checked, planned, drawn.

    def texts(self):
        """Return the text of each field (not ``methods``) and the methods ticked."""
        texts = {key: str(handle.value) for key, handle in self.fields.items()}
        return texts, [m for m, box in self.methods.items() if box.value]

    def _plan_loop(self):
        while not self._closed:
            self._changed.wait()
            if self._closed:
                return
            self._changed.clear()
            texts, methods = self.texts()
            began = time.perf_counter()
            try:
                case = read_case(texts, methods)
                plans = plan_case(case)
            except FieldError as err:
                self._show_error(err.field, str(err))
                continue
            except Exception as err:  # noqa: B902 - the page lives on; the line says what
                self._show_error(None, f'{type(err).__name__}: {err}')
                continue
            planned = time.perf_counter() - began
            if self._changed.is_set():
                continue
            self._draw(case, plans, planned)

    def _show_error(self, field, message):
        with self.server.atomic():
            for key, handle in self.errors.items():
                if key == field:
                    handle.content = error_html(message)
                    handle.visible = True
                else:
                    handle.visible = False
            self.status.content = ('**Not planned** — the last good picture stays: '
                                   f'{_markdown_text(message)}')

    def _draw(self, case, plans, planned):
        with self._lock:
            self.case, self.plans = case, plans
            self.drawn += 1
        methods = tuple(plans)
        duration = max(float(traj.duration) for traj in plans.values())
        with self.server.atomic():
            for handle in self.errors.values():
                handle.visible = False
            self._draw_scene(case, plans)
            if self.shown.value not in methods:
                self.shown.options = methods
                self.shown.value = methods[0]
            else:
                self.shown.options = methods
            self.time.max = duration
            self.time.step = max(duration / 1000, 1e-6)
            if self.time.value > duration:
                self.time.value = 0.0
            self.metrics.content = markdown_table([metrics_row(m, tr) for m, tr in
                                                   plans.items()])
            counts = ', '.join(f'{m} {len(tr):,}' for m, tr in plans.items())
            self.status.content = (f'Planned in {planned * 1e3:.1f} ms (plan {self.drawn}) — '
                                   f'samples: {counts}; {duration:g} s')
            self._charts(methods, duration)
            self._show_method()

    def _draw_scene(self, case, plans):
        # One point cloud for every method's traces: in software GL the page builds it in a
        # few ms, where thick lines took hundreds (the geometry of each rebuilt per redraw).
        clouds = [draw.trace_points(traj.quaternions, color=draw.METHOD_COLORS[method])
                  for method, traj in plans.items()]
        draw.add_traces(self.server, f'{ROOT}/traces', clouds)
        keys = next(iter(plans.values())).keys
        for i, key in enumerate(keys):
            if i == len(self._keys):
                self._keys.append(draw.add_frame(self.server, f'{ROOT}/keys/{i}', key,
                                                 length=1.0, radius=0.006))
            self._keys[i].wxyz = draw.wxyz(key)
            self._keys[i].visible = True
        for frame in self._keys[len(keys):]:
            frame.visible = False

    def _charts(self, methods, duration):
        grid = draw.time_grid(duration)
        self._grid = grid
        self._columns = []
        for index, _ in enumerate(CHARTS):
            columns = []
            for traj in self.plans.values():
                values = (traj.speed, np.linalg.norm(traj.angular_velocity, axis=1),
                          np.linalg.norm(traj.angular_acceleration, axis=1),
                          np.linalg.norm(traj.angular_jerk, axis=1))[index]
                columns.append(draw.on_grid(grid, traj.t, values))
            self._columns.append(columns)
        if methods != self._chart_methods:
            series = draw.plot_series(methods, [draw.METHOD_COLORS[m] for m in methods])
            for chart in self.charts:
                chart.series = series
            self._chart_methods = methods
        self._cursor(self.time.value, force=True)

    def _cursor(self, at, force=False):
        now = time.monotonic()
        if not force and now - self._cursor_at < CURSOR_PERIOD_S:
            return
        self._cursor_at = now
        for chart, columns in zip(self.charts, self._columns):
            chart.data = draw.with_cursor(self._grid, columns, at)

    # The moving frame.

    def _show_method(self):
        self._seek(self.time.value)
        with self._lock:
            case, plans = self.case, self.plans
        method = self.shown.value
        if case is None or method not in plans:
            return
        self.copy_command.content = ('The `plan` command (csv on stdout):\n\n```sh\n'
                                     + command_line(case, method, wrap=True)
                                     + '\n```')
        self.copy_yaml.content = ("The node's params file (`orient_traj_node --ros-args "
                                  '--params-file FILE`):\n\n```yaml\n'
                                  + params_yaml(case, method) + '```')

    def orientation_at(self, at):
        """Return the shown method's orientation at time `at` (None before a plan)."""
        traj = self.plans.get(self.shown.value)
        if traj is None:
            return None
        i = int(np.clip(np.searchsorted(traj.t, at), 0, len(traj) - 1))
        return traj.quaternions[i]

    def _seek(self, at):
        q = self.orientation_at(at)
        if q is not None:
            self.moving.wxyz = draw.wxyz(q)
        self._cursor(at)

    def _set_playing(self, playing):
        self._playing = playing
        self.play.label = 'Pause' if playing else 'Play'

    def _play_loop(self):
        last = time.monotonic()
        while not self._closed:
            time.sleep(FRAME_PERIOD_S)
            now = time.monotonic()
            step, last = (now - last) * float(self.speed.value), now
            if not self._playing or not self.plans:
                continue
            at = float(self.time.value) + step
            if at > self.time.max:
                at = 0.0
            self.time.value = at
            self._seek(at)

    def _export(self, client, kind):
        traj = self.plans.get(self.shown.value)
        if traj is None or client is None:
            return
        text = traj.to_csv() if kind == 'csv' else traj.to_json() + '\n'
        client.send_file_download(f'{self.shown.value}.{kind}', text.encode('utf-8'),
                                  save_immediately=True)

    def set_visible(self, visible):
        """Show or hide the view's scene."""
        self.root.visible = visible

    def close(self):
        """End the view's threads."""
        self._closed = True
        self._changed.set()


def _markdown_text(text):
    return ''.join('\\' + c if c in '\\`*_{}[]()#+-.!|<>~' else c for c in text)
