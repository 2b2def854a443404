"""
``orient-traj gui``: the page's three views on one guarded server, until SIGINT.

:func:`build` lays out the page (a ``View`` switch, then the Design, Bags and Live views
in folders of their own, the sphere shared), :func:`serve` prints the URL and waits.
"""
import contextlib
import dataclasses
import signal
import sys
import threading

VIEWS = ('Design', 'Bags', 'Live')


@dataclasses.dataclass
class Page:
    """The running page: its server, guard and views."""

    server: object
    guard: object
    design: object
    bags: object
    live: object
    url: str

    def close(self):
        """End the views' threads, the ROS client and the server."""
        self.design.close()
        self.live.close()
        self.server.stop()


def build(host='127.0.0.1', port=8080, bags='.', node='/orient_traj', log=None,
          live_client=None):
    """
    Start the page's server with its three views; return the :class:`Page`.

    Parameters
    ----------
    host, port : str, int
        Where it listens (port 0: any free one).
    bags : str
        The directory whose bags the Bags view lists; nothing outside it is opened.
    node : str
        The node the Live view watches and drives.
    log : callable, optional
        Where the guard's lines go (default: stderr).
    live_client : callable, optional
        Makes the Live view's ROS client (tests; default the rclpy one).

    """
    from orient_traj.gui import draw, server as page_server
    from orient_traj.gui.bags import BagsView
    from orient_traj.gui.design import DesignView
    from orient_traj.gui.live import LiveView

    server, guard = page_server.start(host, port, log=log or _stderr)
    server.initial_camera.position = (2.2, 2.0, 1.6)
    server.initial_camera.look_at = (0.0, 0.0, 0.0)
    server.initial_camera.up = (0.0, 0.0, 1.0)
    server.scene.set_up_direction('+z')
    # No environment map: lit by it, lines render washed out in software GL, at a few frames
    # a second.
    server.scene.configure_environment_map(None)
    draw.add_sphere(server)
    gui = server.gui
    switch = gui.add_button_group('View', VIEWS)
    folders = {}
    with gui.add_folder('Design') as folders['Design']:
        design = DesignView(server)
    with gui.add_folder('Bags', visible=False) as folders['Bags']:
        bags_view = BagsView(server, bags)
    with gui.add_folder('Live', visible=False) as folders['Live']:
        live = LiveView(server, node, client_factory=live_client)
    views = {'Design': design, 'Bags': bags_view, 'Live': live}

    def show(name):
        with server.atomic():
            for view, folder in folders.items():
                folder.visible = view == name
                views[view].set_visible(view == name)

    switch.on_click(lambda event: show(event.target.value))
    show('Design')
    return Page(server, guard, design, bags_view, live, guard.url(server.get_port()))


def _stderr(line):
    print(f'orient-traj gui: {line}', file=sys.stderr, flush=True)


def serve(host, port, bags, node, closing=contextlib.nullcontext):
    """
    Run the page until SIGINT or SIGTERM; return 0.

    `closing` makes the context the page is closed in (the command line's bounds its time).
    """
    from orient_traj.gui.guard import is_loopback
    if not is_loopback(host):
        _stderr(f'warning: listening on {host}, beyond this machine: the page can move a '
                'robot; only a browser given the token in the URL gets in')
    done = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: done.set())
    page = build(host, port, bags, node)
    print(f'orient-traj gui: open {page.url}  (Ctrl-C ends it)', flush=True)
    try:
        done.wait()
    finally:
        with closing():
            page.close()
    return 0
