"""
The Live view: a running node's stream as it arrives, its diagnostics, and its controls.

ROS is reached only through :class:`orient_traj.ros.gui_client.LiveClient`, which spins on a
thread of its own; this view reads its buffers a few times a second (decimated to what the
page can draw) and sends what the buttons and the gizmo ask for from the page's callback
threads, waiting for the node's answer there, never on the page.
"""
import threading
import time

import numpy as np

from orient_traj.errors import OrientationError
from orient_traj.gui import draw
from orient_traj.gui.design import error_html
from orient_traj.text import parse_orientation
from orient_traj.timing import PROFILES
from orient_traj.trajectory import METHODS

ROOT = '/live'
# The frame and the last stamp are updated this often, the trace and the plot of the last
# seconds less often (redrawing them costs the page the most).
UPDATE_PERIOD_S = 0.05
TRACE_PERIOD_S = 0.3
CHART_PERIOD_S = 1.0
TRACE_SECONDS = 5.0


class LiveView:
    """
    The Live view's elements, its scene under ``/live`` and its updating thread.

    Parameters
    ----------
    server : viser.ViserServer
        The page's server.
    node : str
        The node watched and driven (``/orient_traj``).
    client_factory : callable, optional
        Makes the ROS client from `node` (default :class:`~orient_traj.ros.gui_client.
        LiveClient`); it is made on the view's thread, so the page starts without ROS.

    """

    def __init__(self, server, node, client_factory=None):
        self.server = server
        self.node = node
        self.client = None
        self._factory = client_factory
        gui = server.gui
        self.connection = gui.add_markdown(f'Looking for the node `{node}` …')
        self.latest = gui.add_html('')
        self.diagnostics = gui.add_markdown('')
        self.start = gui.add_button('Start')
        self.stop = gui.add_button('Stop')
        self.goal = gui.add_text('Goal', 'euler_WUW(0, 2.3562, -pi/2)',
                                 hint='orientation text, sent as ~/goal')
        self.send = gui.add_button('Send goal')
        self.answer = gui.add_html('', visible=False)
        with gui.add_folder('Parameters'):
            self.method = gui.add_dropdown('method', METHODS, initial_value='slerp')
            self.profile = gui.add_dropdown('profile', PROFILES, initial_value='linear')
            self.limits = {name: gui.add_text(name, '0.0') for name in
                           ('max_velocity', 'max_acceleration', 'max_jerk')}
            self.apply = gui.add_button('Set parameters')
        self.chart = draw.add_chart(server, '‖ω‖ (rad/s), last seconds', ('‖ω‖',),
                                    (draw.AXIS_COLORS[2],), marks='now')
        self.root = server.scene.add_frame(ROOT, show_axes=False, visible=False)
        self.frame = draw.add_frame(server, f'{ROOT}/frame', (0, 0, 0, 1), radius=0.02)
        self.gizmo = server.scene.add_transform_controls(
            f'{ROOT}/gizmo', scale=1.3, disable_axes=True, disable_sliders=True,
            depth_test=False)
        self.gizmo.on_update(self._gizmo_moved)
        self.start.on_click(lambda _: self._command('~/start', lambda c: c.start()))
        self.stop.on_click(lambda _: self._command('~/stop', lambda c: c.stop()))
        self.send.on_click(lambda _: self._send_text())
        self.apply.on_click(lambda _: self._set_parameters())
        self._trace = None
        self._sent_at = -10.0
        self._charted = 0.0
        self._dragging = False
        self._closed = False
        self._thread = threading.Thread(target=self._loop, name='live-view', daemon=True)
        self._thread.start()

    def _loop(self):
        try:
            if self._factory is None:
                from orient_traj.ros.gui_client import LiveClient
                self._factory = LiveClient
            self.client = self._factory(self.node)
        except Exception as err:  # noqa: B902 - without ROS the other views still work
            self.connection.content = f'No ROS client: {type(err).__name__}: {err}'
            return
        drawn, traced, said = -1, 0.0, None
        while not self._closed:
            time.sleep(UPDATE_PERIOD_S)
            view = self.client.snapshot(TRACE_SECONDS)
            if not view['connected'] and not view['received']:
                self.connection.content = (f'No node `{self.node}` yet: waiting for its '
                                           'stream (start it, e.g. `orient-traj node`).')
            elif not view['connected']:
                self.connection.content = f'The node `{self.node}` is gone: waiting for it.'
            else:
                self.connection.content = f'Connected to `{self.node}`.'
            if view['diagnostics'] is not said:
                said = view['diagnostics']
                self._show_diagnostics(said)
            if view['received'] == drawn or not len(view['t']):
                continue
            drawn = view['received']
            whole = time.monotonic() - traced >= TRACE_PERIOD_S
            traced = time.monotonic() if whole else traced
            self._show_stream(view, whole)

    def _show_stream(self, view, whole):
        t, q = view['t'], view['quaternions']
        with self.server.atomic():
            self.frame.wxyz = draw.wxyz(q[-1])
            if whole and not self._dragging and not self._sent_recently():
                self.gizmo.wxyz = draw.wxyz(q[-1])
            if whole and len(q) >= 2:
                points, colors = draw.trace_points(q)
                # Replaced in place: a new cloud each time costs the page twice as much.
                if self._trace is None:
                    self._trace = draw.add_traces(self.server, f'{ROOT}/trace',
                                                  [(points, colors)])
                else:
                    self._trace.points, self._trace.colors = points, colors
            if time.monotonic() - self._charted >= CHART_PERIOD_S and \
                    len(view['omega_t']) >= 2:
                self._charted = time.monotonic()
                wt = view['omega_t'] - view['omega_t'][-1]
                index = draw.decimated(len(wt), draw.MOST_PLOT_POINTS)
                norms = np.linalg.norm(view['omega'][index], axis=1)
                self.chart.data = draw.with_marks(wt[index], [norms], [0.0])
            self.latest.content = (f'<div>{view["received"]:,} samples received; the last '
                                   f'stamped <span id="orient-traj-stamp">{t[-1]:.3f}</span>'
                                   '</div>')

    def _show_diagnostics(self, status):
        if status is None:
            return
        values = ', '.join(f'{k} {v}' for k, v in status['values'].items())
        self.diagnostics.content = (f'**/diagnostics** {status["level"]}: '
                                    f'{status["message"]} — {values}')

    def _say(self, ok, message):
        self.answer.content = error_html(message) if not ok else \
            f'<div class="orient-traj-answer">{message}</div>'
        self.answer.visible = True

    def _command(self, what, call):
        if self.client is None:
            return self._say(False, f'{what}: no ROS client yet')
        ok, message = call(self.client).wait()
        return self._say(ok, f'{what}: {message}')

    def _sent_recently(self):
        return time.monotonic() - self._sent_at < 1.0

    def send_goal(self, q, what):
        """Send the goal `q` (x, y, z, w) as ``~/goal``; say what was sent."""
        from orient_traj.text import format_orientation
        if self.client is None:
            return self._say(False, f'{what}: no ROS client yet')
        frame = self.client.send_goal(q)
        self._sent_at = time.monotonic()
        if frame is None:
            return self._say(False, f'{what}: not sent: the node does not listen to ~/goal')
        return self._say(True, f'{what}: sent {format_orientation(q)} in frame {frame}')

    def _send_text(self):
        try:
            q = parse_orientation(self.goal.value, name='goal')
        except OrientationError as err:
            return self._say(False, str(err))
        return self.send_goal(q, 'Send goal')

    def _gizmo_moved(self, event):
        phase = getattr(event, 'phase', None)
        self._dragging = phase not in ('end', None)
        if phase == 'end':
            self.send_goal(np.roll(np.asarray(self.gizmo.wxyz, dtype=float), -1), 'gizmo')

    def _set_parameters(self):
        values = {'method': self.method.value, 'profile': self.profile.value}
        for name, handle in self.limits.items():
            try:
                values[name] = float(handle.value)
            except ValueError:
                return self._say(False, f'{name}: must be a number: {handle.value!r}')
        self._command('set_parameters', lambda c: c.set_parameters(values))

    def set_visible(self, visible):
        """Show or hide the view's scene."""
        self.root.visible = visible

    def close(self):
        """End the updating thread and the ROS client."""
        self._closed = True
        self._thread.join(timeout=2.0)
        if self.client is not None:
            self.client.close()
