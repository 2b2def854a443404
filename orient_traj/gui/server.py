"""
The page's server: viser's, with :class:`~orient_traj.gui.guard.Guard` in front of it.

viser serves its page and its WebSocket from one ``websockets`` server and has no check of
``Origin`` or ``Host`` of its own. :func:`start` wraps the ``process_request`` hook viser
gives that server (called for every HTTP request and every WebSocket handshake before they
are answered) with the guard, while viser starts it; a refused request gets ``403`` and
never reaches viser.
"""
import contextlib
import http
import threading

from orient_traj.gui.guard import Guard

# viser calls websockets.asyncio.server.serve while its server starts: one start at a time.
_PATCH_LOCK = threading.Lock()


class GuardNotInstalled(RuntimeError):
    """viser started its server without the hook the guard wraps: it would be unguarded."""


@contextlib.contextmanager
def _guarded_serve(guard, installed):
    import websockets.asyncio.server as ws_server

    original = ws_server.serve

    def serve(handler, *args, process_request=None, **kwargs):
        def check(connection, request):
            port = connection.local_address[1]
            websocket = request.headers.get('Upgrade', '').lower() == 'websocket'
            headers, reason = {}, None
            for name in ('Host', 'Origin', 'Cookie'):
                values = request.headers.get_all(name)
                if len(values) > 1:
                    reason = f'{name}: must be sent once: sent {len(values)} times'
                elif values:
                    headers[name] = values[0]
            reason = reason or guard.refusal(request.path, headers, port, websocket)
            if reason is not None:
                guard.note_refusal(reason)
                return connection.respond(http.HTTPStatus.FORBIDDEN, reason + '\n')
            response = process_request(connection, request) if process_request else None
            cookie = guard.cookie()
            if response is not None and cookie is not None:
                response.headers['Set-Cookie'] = cookie
            return response

        installed.append(process_request is not None)
        return original(handler, *args, process_request=check, **kwargs)

    with _PATCH_LOCK:
        ws_server.serve = serve
        try:
            yield
        finally:
            ws_server.serve = original


def start(host, port, guard=None, log=None):
    """
    Start viser's server on `host`:`port` behind a guard; return ``(server, guard)``.

    Parameters
    ----------
    host : str
        The address to bind (loopback, or another with the token).
    port : int
        The port (0: any free one; viser takes the next free one if it is taken).
    guard : Guard, optional
        Default: a new one for `host`, whose refusals go to `log`.
    log : callable, optional
        Where the guard's lines go.

    Raises
    ------
    GuardNotInstalled
        viser's server started without the request hook (a viser this was not made for).

    """
    import rich
    import viser
    from viser import _messages

    # viser prints a banner of its own URL (without the token) and a line as it stops.
    rich.get_console().quiet = True
    guard = guard or Guard(host, log=log)
    installed = []
    with _guarded_serve(guard, installed):
        server = viser.ViserServer(host=host, port=port, verbose=False)
    if installed != [True]:
        server.stop()
        raise GuardNotInstalled('viser started its server without a request hook to guard: '
                                f'hooks seen {installed}')
    # viser's share button opens a tunnel through a public relay: a page that can move a
    # robot stays on this machine, so the button is hidden and the request it sends unheard.
    server._websock_server.unregister_handler(_messages.ShareUrlRequest)
    server.gui.configure_theme(show_share_button=False, control_width='large',
                               control_layout='fixed')
    return server, guard
