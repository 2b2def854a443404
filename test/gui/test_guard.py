"""The page's server answers its own origin only, needs the token off loopback, ends on SIGINT."""
import os
import signal
import time
import urllib.error
import urllib.request

from conftest import Gui, wait_until
from orient_traj.gui.guard import Guard
import pytest
import websockets
import websockets.sync.client

EVIL = 'http://evil.example'
SUBPROTOCOL = 'viser-v1.1.1'


def _http(url, headers=None):
    request = urllib.request.Request(url, headers=headers or {})
    try:
        with urllib.request.urlopen(request, timeout=10) as answer:
            return answer.status, answer.read()
    except urllib.error.HTTPError as err:
        return err.code, err.read()


def _websocket(url, origin, extra=None):
    """Open a WebSocket as a browser page of `origin` would; return 101 or the refusal."""
    try:
        with websockets.sync.client.connect(
                url.replace('http://', 'ws://'), origin=origin, open_timeout=10,
                subprotocols=[SUBPROTOCOL], additional_headers=extra) as connection:
            # What a page of another site would send: a click on Start, if it got in.
            connection.send(b'\x00')
            return 101
    except websockets.exceptions.InvalidStatus as err:
        return err.response.status_code


@pytest.fixture
def goals():
    """Every message on /guarded/orient_traj/goal and ~/start requests while the test runs."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('goal_listener', namespace='/guarded', context=context)
    heard = []
    node.create_subscription(PoseStamped, '/guarded/orient_traj/goal', heard.append, 10)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    yield heard, lambda seconds: [executor.spin_once(timeout_sec=0.05)
                                  for _ in range(int(seconds / 0.05))]
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def test_another_origin_is_refused_and_sends_nothing(goals, scratch):
    """HTTP and WebSocket from evil.example or a rebound Host: 403, and no goal is sent."""
    heard, spin = goals
    gui = Gui('--bags', str(scratch), '--node', '/guarded/orient_traj')
    try:
        own = gui.url.rstrip('/')
        assert _http(gui.url)[0] == 200
        assert _websocket(gui.url, own) == 101
        status, body = _http(gui.url, {'Origin': EVIL})
        assert status == 403 and b'Origin' in body
        assert _http(gui.url, {'Host': f'evil.example:{gui.port}'})[0] == 403
        assert _websocket(gui.url, EVIL) == 403
        assert _websocket(gui.url, None) == 403
        assert _websocket(gui.url, f'http://evil.example:{gui.port}',
                          {'Host': f'evil.example:{gui.port}'}) == 403
        spin(1.0)
        assert heard == []
    finally:
        status, err = gui.stop()
    assert status == 0, err
    assert 'refused a request' in err


def test_off_loopback_the_token_is_needed():
    """Bound beyond loopback: without the printed token 403, with it 200 and a cookie."""
    gui = Gui('--host', '0.0.0.0')
    try:
        assert 'token=' in gui.url
        local = gui.url.replace('0.0.0.0', '127.0.0.1')
        bare = local.split('?')[0]
        assert _http(bare)[0] == 403
        assert _http(bare + '?token=wrong')[0] == 403
        assert _websocket(bare, bare.rstrip('/')) == 403
        assert _http(local)[0] == 200
        token = local.split('token=')[1]
        cookie = {'Cookie': f'orient_traj_token={token}'}
        assert _http(bare + 'index.html', cookie)[0] == 200
        assert _websocket(bare, bare.rstrip('/'), cookie) == 101
    finally:
        status, err = gui.stop()
    assert status == 0, err
    assert 'warning: listening on 0.0.0.0' in err


def test_sigint_ends_it_with_nothing_left(browser):
    """SIGINT with a page connected: exit 0 within seconds; no child, the port free again."""
    gui = Gui()
    page = browser.new_page()
    page.goto(gui.url)
    page.get_by_text('Planned in').first.wait_for(timeout=30_000)
    children = open(f'/proc/{gui.process.pid}/task/{gui.process.pid}/children').read().split()
    began = time.monotonic()
    status, err = gui.stop()
    took = time.monotonic() - began
    page.close()
    assert status == 0, err
    assert took < 5.0
    for child in children:
        assert not os.path.exists(f'/proc/{child}'), f'child {child} is left'
    assert _connection_refused(gui.url)


def _connection_refused(url):
    try:
        urllib.request.urlopen(url, timeout=2)
    except urllib.error.URLError as err:
        return isinstance(err.reason, ConnectionRefusedError)
    return False


@pytest.mark.parametrize('headers, websocket, refused', [
    ({'Host': '127.0.0.1:80'}, False, None),
    ({'Host': 'localhost:80', 'Origin': 'http://localhost:80'}, True, None),
    ({'Host': '[::1]:80', 'Origin': 'http://[::1]:80'}, True, None),
    ({'Host': '127.0.0.1:81'}, False, 'Host'),
    ({}, False, 'Host'),
    ({'Host': '127.0.0.1:80', 'Origin': 'http://localhost:80'}, False, 'Origin'),
    ({'Host': '127.0.0.1:80', 'Origin': 'null'}, True, 'Origin'),
    ({'Host': '127.0.0.1:80'}, True, 'Origin'),
])
def test_guard_rules_on_loopback(headers, websocket, refused):
    """Host one of this server's loopback names; Origin, where sent, that same host."""
    reason = Guard('127.0.0.1').refusal('/', headers, 80, websocket)
    assert (reason is None) if refused is None else reason.startswith(refused + ':')


def test_refusals_are_said_at_most_once_a_second():
    """A flood of refused requests is one line, then a count of those not said."""
    lines = []
    guard = Guard('127.0.0.1', log=lines.append)
    for _ in range(1000):
        guard.note_refusal('Origin: x')
    assert len(lines) == 1 and guard.refused == 1000
    guard._said_at -= 2
    guard.note_refusal('Origin: x')
    assert len(lines) == 2 and '(and 999 more refused' in lines[1]


def test_the_share_button_request_is_unheard():
    """The viser share-link request (a tunnel through a public relay) has no handler."""
    from orient_traj.gui import server as page_server
    from viser import _messages
    server, _ = page_server.start('127.0.0.1', 0)
    try:
        assert _messages.ShareUrlRequest not in server._websock_server._incoming_handlers
    finally:
        server.stop()


def test_sigterm_too(scratch):
    """SIGTERM ends it as SIGINT does."""
    gui = Gui('--bags', str(scratch))
    gui.process.send_signal(signal.SIGTERM)
    wait_until(lambda: gui.process.poll() is not None, 'the gui to end', 10)
    assert gui.process.returncode == 0
