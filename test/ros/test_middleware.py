"""The node's Fast DDS profile: when it is used, that Fast DDS obeys it, what it cuts."""
import os
import random
import signal
import subprocess
import sys
import time
import warnings

from orient_traj.ros import middleware
import pytest
import rclpy
from support import NODE, plan_helper, wait

# What participants joining do to the stream is bench/join.py's measurement, run short.
from bench import join  # noqa: E402,I100

VARIABLE = middleware.VARIABLES[0]
# How long the listeners' wake-ups are counted, s.
COUNTED_S = 1.5


def environment(profile, domain):
    """Return this process's environment with Fast DDS's profile `profile`, in `domain`."""
    env = join.environment(profile)
    env['ROS_DOMAIN_ID'] = str(domain)
    return env


def own_ports(domain):
    """Return the range of the ports of the participants of `domain` (RTPS: 7400 + 250 d)."""
    return range(7400 + 250 * domain, 7400 + 250 * (domain + 1))


def fresh_domain():
    """
    Return a ROS domain id of which no shared-memory port is left in /dev/shm.

    A port keeps the health-check time of the process that made it for as long as its file
    is there (a killed process leaves it behind), so the ports of the participants counted
    here must be made by them.

    """
    left = [int(name[len('fastrtps_port'):]) for name in os.listdir('/dev/shm')
            if name.startswith('fastrtps_port') and name[len('fastrtps_port'):].isdigit()]
    for domain in random.Random().sample(range(102, 200), 98):
        if not any(port in own_ports(domain) for port in left):
            return domain
    pytest.skip('every ROS domain 102-199 has shared-memory ports left in /dev/shm')


# -- when the node gives itself the profile ------------------------------------------


def test_the_profile_is_used_when_none_is_chosen(tmp_path):
    environ = {}
    said = middleware.use_profile(environ, str(tmp_path))
    assert environ == {VARIABLE: middleware.PROFILE}
    assert said == (f'middleware: Fast DDS profile {middleware.PROFILE} (shared-memory ports '
                    f'health-checked in {middleware.health_check_ms()} ms, not 1000 ms)')


def test_the_profile_given_by_its_path_is_said_so(tmp_path):
    environ = {VARIABLE: os.path.join(os.path.dirname(middleware.PROFILE), '.', 'fastdds.xml')}
    said = middleware.use_profile(dict(environ), str(tmp_path))
    assert said == middleware.use_profile({}, str(tmp_path))


@pytest.mark.parametrize('variable', middleware.VARIABLES)
def test_a_profile_of_the_users_is_left_alone(variable, tmp_path):
    mine = tmp_path / 'robot.xml'
    mine.write_text('<profiles/>')
    environ = {variable: str(mine)}
    said = middleware.use_profile(environ, str(tmp_path))
    assert environ == {variable: str(mine)}
    assert said == (f"middleware: {variable} is set ('{mine}'), so Fast DDS uses that "
                    "profile, not orient_traj's")


def test_a_profile_that_is_not_there_is_said_so(tmp_path):
    environ = {VARIABLE: '/etc/robot/fastdds.xml'}
    said = middleware.use_profile(environ, str(tmp_path))
    assert environ == {VARIABLE: '/etc/robot/fastdds.xml'}
    assert said == (f"middleware: {VARIABLE} names no file ('/etc/robot/fastdds.xml'), so "
                    "Fast DDS runs on its defaults, not on orient_traj's profile")


def test_a_profile_in_the_working_directory_is_left_alone(tmp_path):
    (tmp_path / middleware.WORKING_DIRECTORY_PROFILE).write_text('<profiles/>')
    environ = {}
    said = middleware.use_profile(environ, str(tmp_path))
    assert environ == {}
    assert said == (f'middleware: Fast DDS uses {middleware.WORKING_DIRECTORY_PROFILE} from '
                    f"{tmp_path}, not orient_traj's profile")
    # ... unless Fast DDS is told to skip that file.
    environ = {'SKIP_DEFAULT_XML_FILE': '1'}
    middleware.use_profile(environ, str(tmp_path))
    assert environ[VARIABLE] == middleware.PROFILE


@pytest.mark.parametrize('rmw, used', [
    ('', True), ('rmw_fastrtps_cpp', True), ('rmw_fastrtps_dynamic_cpp', True),
    ('rmw_cyclonedds_cpp', False), ('rmw_connextdds', False)])
def test_only_fast_dds_is_given_the_profile(rmw, used, tmp_path):
    environ = {'RMW_IMPLEMENTATION': rmw}
    said = middleware.use_profile(environ, str(tmp_path))
    assert (VARIABLE in environ) == used
    assert (said is not None) == used


# -- what Fast DDS does with it --------------------------------------------------------


def listener_wakes(pid, domain, seconds=COUNTED_S):
    """
    Count the wake-ups of the listeners of `pid`'s own shared-memory ports in `seconds`.

    An idle listener wakes once every third of its port's health-check time, to show that
    it is alive (``port_wait_timeout_ms`` in Fast DDS's SharedMemGlobal.hpp): with the
    default 1000 ms, 4 or 5 times in 1.5 s; with orient_traj's 150 ms, 30 times. Fast DDS
    names each listener thread ``dds.shm.<port>``; ports outside the domain's range are
    shared with every other participant on the machine (and made by whichever came first).

    """
    def switches():
        found = {}
        for task in os.listdir(f'/proc/{pid}/task'):
            try:
                with open(f'/proc/{pid}/task/{task}/comm') as comm:
                    name = comm.read().strip()
                port = name[len('dds.shm.'):]
                if (name.startswith('dds.shm.') and port.isdigit()
                        and int(port) in own_ports(domain)):
                    with open(f'/proc/{pid}/task/{task}/status') as status:
                        found[task] = int(next(line for line in status if line.startswith(
                            'voluntary_ctxt_switches')).split()[1])
            except OSError:
                pass  # a thread that ended meanwhile
        return found

    wait(switches, f'the shared-memory listeners of process {pid}')
    before = switches()
    time.sleep(seconds)
    after = switches()
    return [after[task] - before[task] for task in before if task in after]


def expected_wakes(health_check_ms, seconds=COUNTED_S):
    return seconds / (health_check_ms / 3 / 1000)


@pytest.mark.parametrize('profile', [middleware.PROFILE, None])
def test_fast_dds_checks_the_ports_as_the_profile_says(profile):
    domain = fresh_domain()
    participant = subprocess.Popen([sys.executable, '-c', join.PARTICIPANT, 'probe', '30'],
                                   env=environment(profile, domain))
    try:
        wakes = listener_wakes(participant.pid, domain)
    finally:
        # Not killed: it closes its ports, which would otherwise stay behind.
        participant.send_signal(signal.SIGINT)
        participant.wait(timeout=20)
    assert wakes
    if profile is None:
        # Fast DDS's default (1000 ms): a listener wakes about 4.5 times, more only when
        # data comes.
        assert max(wakes) <= 10, wakes
    else:
        assert min(wakes) >= expected_wakes(middleware.health_check_ms()) / 2, wakes


def test_the_node_and_its_plan_helper_use_the_profile():
    domain = fresh_domain()
    node = subprocess.Popen([NODE], env=environment(None, domain), stderr=subprocess.PIPE,
                            text=True)
    try:
        node_wakes = listener_wakes(node.pid, domain)
        # By now (1.5 s on) the node has started its helper.
        helper_wakes = listener_wakes(plan_helper(node.pid), domain)
    finally:
        node.send_signal(signal.SIGINT)
        status = node.wait(timeout=20)
    log = node.stderr.read()
    assert status == 0, log
    least = expected_wakes(middleware.health_check_ms()) / 2
    assert node_wakes and min(node_wakes) >= least, node_wakes
    assert helper_wakes and min(helper_wakes) >= least, helper_wakes
    assert f'middleware: Fast DDS profile {middleware.PROFILE} (' in log


# -- the stall it cuts -----------------------------------------------------------------


def test_participants_that_join_do_not_hold_up_the_stream():
    # Without the profile, the first send to a new participant's shared-memory port held
    # every send of the sender for 333 ms, after about one join in two: the node's stream,
    # or the subscriber's acknowledgements and so its deliveries (bench/join.py). Six
    # participants join here, each with the profile, as every process on the host should
    # have it (README, Limits), this one too.
    rclpy.init()
    try:
        found = join.joins(6.0, 1.0, 4.0)
    finally:
        rclpy.try_shutdown()
    assert found['exit'] == 0
    assert found['joined'] == 6
    assert found['received'] > 9 * 1000  # it streamed while they joined and lived
    assert found['lost'] == 0 and found['steps_exact']
    assert found['longest_ms'] < join.STALL_MS, found['gaps']
    assert any(f'middleware: Fast DDS profile {middleware.PROFILE} (' in line
               for line in found['log']), found['log']
    for name, place in found['stuck']:
        # A bare rclpy process that does not end is no fault of the stream's (which the
        # assertions above have checked all along), but where it waits is worth seeing.
        warnings.warn(f'joiner {name} had not ended {join.ENDING_S:g} s after its lifetime '
                      f'(killed); it was at:\n{place}')
