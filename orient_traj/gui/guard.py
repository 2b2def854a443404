"""
Who may talk to the page's server: its own origin only, and with the token off loopback.

The page can move a robot, so every HTTP request and every WebSocket handshake is checked
before it is answered (:meth:`Guard.refusal`):

- ``Host`` must name this server as the browser reached it: on loopback one of
  ``127.0.0.1``, ``localhost``, ``[::1]`` with the bound port, so that a page of another
  site whose name was made to resolve here (DNS rebinding) is refused;
- ``Origin``, where a browser sends one (it always does for a WebSocket, and for any request
  a script of another site makes), must be ``http://`` and that same host: no other page
  open in the user's browser can drive the server;
- bound to any other address, the request must also carry the token printed in the URL
  (``?token=``, then a cookie the first answer sets).
"""
import hmac
import ipaddress
import secrets
import threading
import time
import urllib.parse

from orient_traj.errors import shown

COOKIE = 'orient_traj_token'
LOOPBACK_NAMES = ('127.0.0.1', 'localhost', '[::1]')
# At most one line a second about refused requests (a page may send thousands).
REFUSAL_LINE_PERIOD_S = 1.0


def is_loopback(host):
    """Tell whether binding to `host` keeps the server to this machine."""
    if host == 'localhost':
        return True
    try:
        return ipaddress.ip_address(host.strip('[]')).is_loopback
    except ValueError:
        return False


def _cookie(header):
    for part in header.split(';'):
        name, _, value = part.strip().partition('=')
        if name == COOKIE:
            return value
    return None


class Guard:
    """
    The check of every request to the page's server.

    Parameters
    ----------
    host : str
        The address the server binds to.
    token : str, optional
        The token a request must carry when `host` is not loopback (default: a new random
        one; ignored on loopback).
    log : callable, optional
        Called with one line when requests are refused (at most one a second, with the
        count of those not said).

    """

    def __init__(self, host, token=None, log=None):
        self.loopback = is_loopback(host)
        self.token = None if self.loopback else (token or secrets.token_urlsafe(18))
        self.host = host
        self.refused = 0
        self._log = log
        self._lock = threading.Lock()
        self._said_at = -REFUSAL_LINE_PERIOD_S
        self._unsaid = 0

    def url(self, port):
        """Return the URL to open (with the token, off loopback)."""
        host = '127.0.0.1' if self.loopback and self.host in ('localhost', '::1') else self.host
        host = f'[{host}]' if ':' in host and not host.startswith('[') else host
        query = f'/?token={self.token}' if self.token else '/'
        return f'http://{host}:{port}{query}'

    def _hosts(self, port):
        if self.loopback:
            return {f'{name}:{port}' for name in LOOPBACK_NAMES}
        return None

    def _has_token(self, path, headers):
        given = urllib.parse.parse_qs(urllib.parse.urlsplit(path).query).get('token', [''])[0]
        given = given or _cookie(headers.get('Cookie', '')) or ''
        return hmac.compare_digest(given.encode(), self.token.encode())

    def refusal(self, path, headers, port, websocket):
        """
        Return why a request is refused, or None if it may be answered.

        Parameters
        ----------
        path : str
            The request's target (path and query).
        headers : mapping
            Its headers (``Host``, ``Origin``, ``Cookie``).
        port : int
            The port the request came in on.
        websocket : bool
            It asks to open a WebSocket (which needs an ``Origin``: browsers always send one).

        """
        host = headers.get('Host')
        origin = headers.get('Origin')
        allowed = self._hosts(port)
        if host is None or (allowed is not None and host.lower() not in allowed):
            return f'Host: must be this server ({self.url(port).split("/")[2]}): {shown(host)}'
        if origin is None:
            if websocket:
                return 'Origin: a WebSocket must come from this page: none sent'
        elif origin.lower() != f'http://{host.lower()}':
            return f"Origin: must be this page's own (http://{host}): {shown(origin)}"
        if self.token is not None and not self._has_token(path, headers):
            return 'token: must be the one in the URL printed at start: missing or wrong'
        return None

    def cookie(self):
        """Return the ``Set-Cookie`` value that lets later requests in (None on loopback)."""
        if self.token is None:
            return None
        return f'{COOKIE}={self.token}; HttpOnly; SameSite=Strict; Path=/'

    def note_refusal(self, reason):
        """Count a refused request; say so in one line, at most once a second."""
        with self._lock:
            self.refused += 1
            now = time.monotonic()
            if now - self._said_at < REFUSAL_LINE_PERIOD_S:
                self._unsaid += 1
                return
            unsaid, self._unsaid, self._said_at = self._unsaid, 0, now
        if self._log is not None:
            more = f' (and {unsaid} more refused since the last line)' if unsaid else ''
            self._log(f'refused a request: {reason}{more}')
