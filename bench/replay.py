"""
Bench the bag layer: what 1 kHz recording costs a streaming loop, and replay fidelity.

1. A 1 kHz loop serializes PoseStamped, QuaternionStamped and TwistStamped for
   ``--duration`` seconds on an absolute schedule, without and then with a ``Recorder``
   (plus a Path and a MarkerArray once): CPU seconds of the process, the loop's own
   lateness, and the ratio.
2. The recorded bag is replayed by ``orient-traj replay --report`` (a separate process)
   into a subscriber process: messages received, lateness p50/p99/max.

Run: ``.venv/bin/python bench/replay.py [--duration 5]``.

"""
import argparse
import os
import subprocess
import sys
import tempfile
import textwrap
import time

from geometry_msgs.msg import PoseStamped, QuaternionStamped, TwistStamped
from nav_msgs.msg import Path
import numpy as np
from orient_traj.bag.reader import BagReader
from orient_traj.bag.recorder import Recorder
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.serialization import serialize_message
from visualization_msgs.msg import Marker, MarkerArray

RATE = 1000
QOS = QoSProfile(depth=10)
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
TOPICS = [('/orient_traj/pose', 'geometry_msgs/msg/PoseStamped', QOS),
          ('/orient_traj/orientation', 'geometry_msgs/msg/QuaternionStamped', QOS),
          ('/orient_traj/twist', 'geometry_msgs/msg/TwistStamped', QOS),
          ('/orient_traj/path', 'nav_msgs/msg/Path', LATCHED),
          ('/orient_traj/markers', 'visualization_msgs/msg/MarkerArray', LATCHED)]

SUBSCRIBER = textwrap.dedent("""\
    import sys, threading
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from geometry_msgs.msg import PoseStamped, QuaternionStamped, TwistStamped
    rclpy.init()
    node = rclpy.create_node('bench_listener')
    count = [0]
    def got(data):
        count[0] += 1
    for name, cls in (('/orient_traj/pose', PoseStamped),
                      ('/orient_traj/orientation', QuaternionStamped),
                      ('/orient_traj/twist', TwistStamped)):
        node.create_subscription(cls, name, got, QoSProfile(depth=1000), raw=True)
    print('ready', flush=True)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    threading.Thread(target=lambda: (sys.stdin.readline(), executor.shutdown()),
                     daemon=True).start()
    executor.spin()
    print(count[0], flush=True)
""")


def stream(seconds, recorder):
    """Run the 1 kHz loop; return (CPU seconds, lateness array in ns)."""
    pose, orientation, twist = PoseStamped(), QuaternionStamped(), TwistStamped()
    path = Path(poses=[PoseStamped() for _ in range(seconds * RATE + 1)])
    markers = MarkerArray(markers=[Marker(points=[p.pose.position for p in path.poses])])
    epoch = time.time_ns()
    if recorder is not None:
        recorder.write('/orient_traj/path', serialize_message(path), epoch)
        recorder.write('/orient_traj/markers', serialize_message(markers), epoch)
    lateness = []
    cpu = time.process_time()
    start = time.monotonic_ns()
    for i in range(seconds * RATE + 1):
        due = start + i * 1_000_000
        remaining = due - time.monotonic_ns()
        if remaining > 0:
            time.sleep(remaining / 1e9)
        lateness.append(time.monotonic_ns() - due)
        stamp = epoch + i * 1_000_000
        for message in (pose, orientation, twist):
            message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp, 10 ** 9)
        pose.pose.orientation.w = orientation.quaternion.w = 1.0 - i * 1e-6
        twist.twist.angular.z = i * 1e-3
        data = [serialize_message(pose), serialize_message(orientation),
                serialize_message(twist)]
        if recorder is not None:
            for (name, _, _), item in zip(TOPICS, data):
                recorder.write(name, item, stamp)
    if recorder is not None:
        recorder.close()
    return time.process_time() - cpu, np.asarray(lateness)


def _ms(values):
    p50, p99 = np.percentile(values, [50, 99]) / 1e6
    return f'p50 {p50:.3f} ms, p99 {p99:.3f} ms, max {values.max() / 1e6:.3f} ms'


def main(argv=None):
    """Run both benches and print their figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--duration', type=int, default=5, help='seconds per run')
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 100 + 1))
    work = tempfile.mkdtemp(prefix='orient_traj_bench_')

    bare_cpu, bare_late = stream(args.duration, None)
    recorder = Recorder(work, 'bench', TOPICS, {'rate': float(RATE)}, 'bench')
    rec_cpu, rec_late = stream(args.duration, recorder)
    reader = BagReader(recorder.path)
    expected = 3 * (args.duration * RATE + 1)
    print(f'1 kHz loop, {args.duration} s, 3 topics (+ Path and MarkerArray once):')
    print(f'  without recording: CPU {bare_cpu:.3f} s; loop lateness {_ms(bare_late)}')
    print(f'  with recording:    CPU {rec_cpu:.3f} s; loop lateness {_ms(rec_late)}')
    print(f'  recording costs {100 * (rec_cpu - bare_cpu) / args.duration:.1f} % of one core '
          f'(CPU ratio {rec_cpu / bare_cpu:.2f}); recorded {reader.message_count - 2} of '
          f'{expected} stream messages, bag {os.path.getsize(reader.files[0]) / 1e6:.2f} MB')

    listener = subprocess.Popen([sys.executable, '-c', SUBSCRIBER], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, text=True)
    listener.stdout.readline()
    replay = subprocess.run(
        [sys.executable, '-c', 'import sys; from orient_traj.cli.bag import replay_main; '
         'sys.exit(replay_main(sys.argv[1:]))', recorder.path, '--report',
         '--topics', *(name for name, _, _ in TOPICS[:3])],
        capture_output=True, text=True)
    listener.stdin.write('\n')
    listener.stdin.flush()
    received = int(listener.stdout.readline() or -1)
    listener.wait(10)
    print('replay into a subscriber process (orient-traj replay --report):')
    for line in (replay.stdout + replay.stderr).strip().splitlines():
        print('  ' + line)
    print(f'  subscriber received {received} of {expected}')


if __name__ == '__main__':
    main()
