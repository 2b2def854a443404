"""The Design view in a real browser: fields, the picture, the metrics, Copy as, Export."""
import os
import signal
import subprocess
import sys

from conftest import CLI, Gui, wait_until
import numpy as np
import orient_traj as ot
from orient_traj.compare import metrics_row
import page as ui
import pytest

NODE = os.path.join(os.path.dirname(sys.executable), 'orient_traj_node')
START = 'euler_WUW(0, 0, 0)'
# One goal in three representations (a turn of 120° about (1, 1, 1)/√3 and two others).
GOALS = ('rpy_deg(30, 20, 75)', 'quaternion(0.5, 0.5, 0.5, 0.5)',
         'matrix(0, -1, 0, 1, 0, 0, 0, 0, 1)')


@pytest.fixture(scope='module')
def gui(tmp_path_factory):
    """Run one `orient-traj gui` for the module."""
    running = Gui('--bags', str(tmp_path_factory.mktemp('bags')))
    yield running
    running.stop()


@pytest.fixture
def page(browser, gui):
    """Open the page afresh (the server's fields are shared: each test sets its own)."""
    opened = ui.open_page(browser, gui.url)
    yield opened
    opened.close()


def _expected(goal, methods, **kwargs):
    options = dict(duration=2.0, rate=50.0, **kwargs)
    return {m: metrics_row(m, ot.plan(START, goal, method=m, **options)) for m in methods}


def _wait_metrics(page, expected):
    def matches():
        try:
            shown = ui.metrics(page)
        except (ValueError, IndexError):
            return False
        if set(shown) != set(expected):
            return False
        return all(np.isclose(shown[m][k], float(f'{v:.6g}'), rtol=1e-5, atol=1e-12)
                   for m, row in expected.items() for k, v in row.items() if k != 'method')
    try:
        return wait_until(matches, f'the metrics of {sorted(expected)}')
    except AssertionError as err:
        raise AssertionError(f'{err}; shown {ui.metrics(page)}, status {ui.status(page)!r}, '
                             f'expected {expected}') from None


def _tick(page, methods):
    for method in ot.METHODS:
        box = ui.field(page, method)
        if box.is_checked() != (method in methods):
            box.click()


def test_goal_in_three_representations_redraws_and_plays(page):
    """Each goal typed redraws the sphere; the table is the core's; Play moves the cursor."""
    ui.type_into(page, 'Start', START)
    _tick(page, ('slerp', 'squad', 'lerp'))
    before = ui.scene_pixels(page)
    for goal in GOALS:
        ui.type_into(page, 'Goal', goal)
        _wait_metrics(page, _expected(goal, ('lerp', 'slerp', 'squad')))
        page.wait_for_timeout(500)
        after = ui.scene_pixels(page)
        assert ui.changed_fraction(before, after) > 0.002, goal
        before = after
    time_box = ui.field(page, 'Time')
    assert float(time_box.input_value()) == 0.0
    ui.button(page, 'Play').click()
    wait_until(lambda: float(time_box.input_value()) > 0.3, 'the time slider to move')
    ui.button(page, 'Pause').click()

    def still():
        before = time_box.input_value()
        page.wait_for_timeout(700)
        return before == time_box.input_value()

    # Updates already sent may still arrive: paused, the time then stays where it stopped.
    wait_until(still, 'the time to stay still once paused', timeout=10)


def test_a_bad_goal_shows_its_line_and_keeps_the_picture(page):
    """A goal the core refuses: its one line beside the field; picture and table stay."""
    ui.type_into(page, 'Start', START)
    _tick(page, ('slerp',))
    ui.type_into(page, 'Goal', GOALS[0])
    expected = _expected(GOALS[0], ('slerp',))
    _wait_metrics(page, expected)
    page.wait_for_timeout(500)
    before = ui.scene_pixels(page)
    ui.type_into(page, 'Goal', 'rpy(1, 2)')
    error = page.locator('.orient-traj-error').filter(visible=True).first
    error.wait_for(timeout=20_000)
    assert error.inner_text() == 'goal: rpy takes 3 values: got 2'
    assert ui.status(page).startswith('Not planned')
    page.wait_for_timeout(500)
    assert ui.changed_fraction(before, ui.scene_pixels(page)) == 0.0
    _wait_metrics(page, expected)


def test_copy_as_command_and_yaml_plan_and_stream_what_is_on_screen(page, scratch):
    """The copied `plan` command prints the plan shown; the copied YAML streams it."""
    goal = 'rpy_deg(0, 40, 90)'
    ui.type_into(page, 'Start', START)
    ui.type_into(page, 'Goal', goal)
    ui.type_into(page, 'Waypoints', 'rpy_deg(0, 60, 0)')
    _tick(page, ('squad',))
    ui.type_into(page, 'Max velocity', '3')
    expected = ot.plan(START, goal, waypoints=['rpy_deg(0, 60, 0)'], method='squad',
                       duration=2.0, rate=50.0, max_velocity=3.0)
    _wait_metrics(page, {'squad': metrics_row('squad', expected)})
    page.get_by_text('Copy as', exact=True).click()
    command = wait_until(lambda: ui.code_blocks(page, 'sh'), 'the plan command')[0]
    yaml_text = ui.code_blocks(page, 'yaml')[0]
    assert command.startswith('orient-traj plan')
    done = subprocess.run(['bash', '-c', command.replace('orient-traj', CLI, 1)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout == expected.to_csv()

    params = scratch / 'params.yaml'
    params.write_text(yaml_text, encoding='utf-8')
    record = scratch / 'runs'
    node = subprocess.Popen([NODE, '--ros-args', '--params-file', str(params), '-p',
                             'autostart:=true', '-p', f'record_dir:={record}'],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        wait_until(lambda: list(record.glob('*/metadata.yaml')), 'the run recorded', 60)
    finally:
        node.send_signal(signal.SIGINT)
        log = node.communicate(timeout=20)[0]
    assert node.returncode == 0, log
    from orient_traj.series import load_series
    (bag,) = record.glob('*/metadata.yaml')
    streamed = load_series(str(bag.parent))
    assert len(streamed.t) == len(expected)
    dots = np.abs(np.sum(streamed.quaternions * expected.quaternions, axis=1))
    assert np.all(dots > 1 - 1e-12)


def test_export_csv_is_what_plan_writes(page, scratch):
    """Export csv downloads the shown method's plan, byte for byte what `plan -o` writes."""
    ui.type_into(page, 'Start', START)
    ui.type_into(page, 'Goal', GOALS[1])
    ui.type_into(page, 'Waypoints', '')
    ui.type_into(page, 'Max velocity', '')
    _tick(page, ('lin_euler', 'slerp'))
    _wait_metrics(page, _expected(GOALS[1], ('lin_euler', 'slerp')))
    with page.expect_download() as download:
        ui.button(page, 'Export csv').click()
    saved = scratch / 'exported.csv'
    download.value.save_as(saved)
    written = scratch / 'written.csv'
    shown = ui.field(page, 'Method shown').input_value()
    done = subprocess.run([CLI, 'plan', '--start', START, '--goal', GOALS[1], '--method', shown,
                           '--duration', '2', '--rate', '50', '-o', str(written)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert download.value.suggested_filename == f'{shown}.csv'
    assert saved.read_bytes() == written.read_bytes()


def test_screenshot_of_every_method_on_one_case(page, scratch):
    """The README's picture, taken here: six methods drawn; ORIENT_TRAJ_SCREENSHOT keeps it."""
    ui.type_into(page, 'Start', START)
    ui.type_into(page, 'Goal', 'euler_WUW(0, 2.3562, -pi/2)')
    ui.type_into(page, 'Waypoints', 'rpy_deg(0, 60, 0)')
    ui.type_into(page, 'Max velocity', '')
    _tick(page, ot.METHODS)
    _wait_metrics(page, {m: metrics_row(m, ot.plan(START, 'euler_WUW(0, 2.3562, -pi/2)',
                                                   waypoints=['rpy_deg(0, 60, 0)'], method=m,
                                                   duration=2.0, rate=50.0))
                         for m in ot.METHODS})
    ui.type_into(page, 'Time', '0.8')
    # Chromium's software WebGL notice is viser's, not ours: closed for the picture.
    notice = page.locator('.mantine-Notification-closeButton')
    if notice.count():
        notice.first.click()
    page.wait_for_timeout(1500)
    path = os.environ.get('ORIENT_TRAJ_SCREENSHOT') or str(scratch / 'gui.png')
    page.screenshot(path=path)
    from matplotlib import image
    pixels = image.imread(path)
    # The scene's left half: the sphere, the traces and the frames drawn on white.
    drawn = np.mean(np.any(pixels[:, :pixels.shape[1] // 2, :3] < 0.9, axis=-1))
    assert drawn > 0.02
