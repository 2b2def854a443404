"""Benchmark `orient-traj gui` in Chromium: a goal typed to its picture, and a live 1 kHz node."""
# Design: the time from a Goal typed (fill + Tab) to the new status line on screen, against
# the plan's own time (the status says it), for one method and all six (2,001 samples each).
# Live: the node streams at 1 kHz (loop); the page's last stamp is read in the browser at
# every animation frame: the delay from a sample's stamp to its being on screen, the updates
# a second, the GUI process's CPU, and the node's lateness (arrival − stamp, p99, in this
# process) with the page watching against without it, interleaved.
#     ./run bench gui [--rounds 3] [--changes 20] [--seconds 5]
import argparse
import os
import random
import re
import signal
import struct
import subprocess
import sys
import time

import numpy as np

os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 101)))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

BIN = os.path.dirname(sys.executable)
ARGS = ['--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist',
        '--no-sandbox']
ROW = ('xpath=//div[contains(@class, "mantine-Flex-root")]'
       '[./div//label[string(.) = "{label}"]]')
GOALS = ['rpy_deg({}, {}, {})'.format(*np.random.default_rng(i).integers(-170, 170, 3))
         for i in range(200)]


def _field(page, label):
    return page.locator(ROW.format(label=label)).filter(visible=True) \
        .locator('input, textarea').filter(visible=True).first


def _status(page):
    return page.get_by_text(re.compile(r'^(Planned in|Not planned)')).first


def _design(page, methods, changes):
    for method in ('lin_euler', 'lin_matrix', 'lerp', 'slerp', 'squad', 'spline'):
        box = _field(page, method)
        if box.is_checked() != (method in methods):
            box.click()
    _field(page, 'Duration').fill('2')
    _field(page, 'Rate').fill('1000')
    _field(page, 'Rate').press('Tab')
    page.wait_for_timeout(1500)
    delays, plans = [], []
    goal_box = _field(page, 'Goal')
    for goal in GOALS[:changes]:
        # Timed in the page: from the input event of the new goal (what the page sends) to
        # the next change of the status line (drawn in the same update as the picture).
        page.evaluate(_CHANGE)
        goal_box.fill(goal)
        delays.append(page.evaluate('() => window.orientTrajChange') / 1e3)
        plans.append(float(re.search(r'Planned in ([\d.]+) ms', _status(page).inner_text())
                           .group(1)) / 1e3)
        page.wait_for_timeout(300)
    return np.array(delays), np.array(plans)


_CHANGE = """() => { window.orientTrajChange = new Promise(resolve => {
  let began = null;
  const status = () => [...document.querySelectorAll('p')].find(
    p => /^(Planned in|Not planned)/.test(p.textContent));
  const before = status().textContent;
  const given_up = performance.now() + 20000;
  document.addEventListener('input', () => { began = performance.now(); },
                            {capture: true, once: true});
  function frame() {
    const now = status();
    if (began !== null && now && now.textContent !== before) {
      resolve(performance.now() - began);
    } else if (performance.now() > given_up) {
      resolve(NaN);
    } else {
      requestAnimationFrame(frame);
    }
  }
  requestAnimationFrame(frame);
}); }"""


class _Lateness:
    def __init__(self, node_name):
        import rclpy
        from geometry_msgs.msg import PoseStamped
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('bench_gui_lateness', context=self.context)
        self.late = []
        self.node.create_subscription(
            PoseStamped, f'{node_name}/pose', self._got,
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE), raw=True)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.since = float('inf')

    def _got(self, data):
        # Read from the serialized message (CDR: the stamp after the 4-byte encapsulation):
        # this process keeps up with 1 kHz, as a deserializing callback would not.
        sec, nanosec = struct.unpack_from('<iI', data, 4)
        stamp = sec + nanosec * 1e-9
        # Only samples stamped while measuring: those queued before are no lateness of now.
        if stamp >= self.since:
            self.late.append(time.time() - stamp)

    def measure(self, seconds):
        self.late = []
        self.since = time.time()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)
        self.since = float('inf')
        return np.percentile(self.late, 99) * 1e3 if self.late else float('nan')


def _cpu(pid):
    with open(f'/proc/{pid}/stat') as stat:
        fields = stat.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


_WATCH = """() => new Promise(resolve => {
  const seen = [];
  let last = null;
  const end = performance.now() + SECONDS * 1000;
  function frame() {
    const el = document.getElementById('orient-traj-stamp');
    const text = el ? el.textContent : null;
    if (text !== null && text !== last) {
      last = text;
      seen.push(Date.now() / 1000 - parseFloat(text));
    }
    if (performance.now() < end) requestAnimationFrame(frame); else resolve(seen);
  }
  requestAnimationFrame(frame);
})"""


def main(argv=None):
    """Run the benchmark; print its figures as ratios against their peers."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--changes', type=int, default=20)
    parser.add_argument('--seconds', type=float, default=5.0)
    parser.add_argument('--live-only', action='store_true', help='only the Live view')
    args = parser.parse_args(argv)
    from playwright.sync_api import sync_playwright

    node_name = '/bench_gui/orient_traj'
    node = subprocess.Popen([os.path.join(BIN, 'orient_traj_node'), '--ros-args', '-r',
                             '__ns:=/bench_gui', '-p', 'rate:=1000.0', '-p', 'duration:=2.0',
                             '-p', 'mode:=loop', '-p', 'autostart:=true'],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    gui = subprocess.Popen([os.path.join(BIN, 'orient-traj'), 'gui', '--port', '0', '--node',
                            node_name], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                           text=True)
    url = re.search(r'open (http://\S+)', gui.stdout.readline()).group(1)
    lateness = _Lateness(node_name)
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path='/usr/bin/chromium', args=ARGS)
            page = browser.new_page(viewport={'width': 1500, 'height': 1000})
            page.goto(url)
            _status(page).wait_for(timeout=60_000)
            cases = (((('slerp',), 'one method'),
                      (('lin_euler', 'lin_matrix', 'lerp', 'slerp', 'squad', 'spline'),
                       'six methods')) if not args.live_only else ())
            for methods, name in cases:
                delays, plans = _design(page, methods, args.changes)
                p95, plan95 = np.percentile(delays, 95), np.percentile(plans, 95)
                print(f'design, {name}, 2,001 samples each: goal to picture p95 '
                      f'{p95 * 1e3:.0f} ms; plan p95 {plan95 * 1e3:.0f} ms; p95 − plan '
                      f'{(p95 - plan95) * 1e3:.0f} ms (target ≤ 250 ms)', flush=True)
            page.locator(ROW.format(label='View')).get_by_role(
                'button', name='Live', exact=True).click()
            page.wait_for_timeout(3000)
            ratios, shown, rates, cpus = [], [], [], []
            for _ in range(args.rounds):
                page.goto('about:blank')
                alone = lateness.measure(args.seconds)
                page.goto(url)
                page.locator(ROW.format(label='View')).get_by_role(
                    'button', name='Live', exact=True).click()
                page.wait_for_timeout(1500)
                cpu0, wall0 = _cpu(gui.pid), time.monotonic()
                seen = page.evaluate(_WATCH.replace('SECONDS', str(args.seconds)))
                cpus.append((_cpu(gui.pid) - cpu0) / (time.monotonic() - wall0))
                watched = lateness.measure(args.seconds)
                ratios.append(watched / alone)
                shown.append(np.percentile(seen, 95) * 1e3 if seen else float('nan'))
                rates.append(len(seen) / args.seconds)
                print(f'live round: stamp to screen p95 {shown[-1]:.0f} ms, {rates[-1]:.1f} '
                      f'updates/s, GUI CPU {cpus[-1] * 100:.0f} % of a core, node lateness '
                      f'p99 {watched:.2f} ms watched / {alone:.2f} ms not = {ratios[-1]:.2f}x',
                      flush=True)
            print(f'live, median of {args.rounds}: stamp to screen p95 '
                  f'{np.median(shown):.0f} ms (≤ 200), {np.median(rates):.1f} updates/s (≥ 10), '
                  f'GUI CPU {np.median(cpus) * 100:.0f} % (≤ 30), lateness ratio '
                  f'{np.median(ratios):.2f}x (≤ 1.2)')
            browser.close()
    finally:
        lateness.node.destroy_node()
        lateness.rclpy.try_shutdown(context=lateness.context)
        for process in (gui, node):
            process.send_signal(signal.SIGINT)
            process.wait(20)
    return 0


if __name__ == '__main__':
    sys.exit(main())
