"""
Real-time scheduling: which policy the node streams at, and how its ~/plan helper leaves it.

The node does not ask for a real-time policy itself; it is started under one, as any
ROS 2 node is: ``chrt -f 50 orient_traj_node`` (or ``ros2 run --prefix 'chrt -f 50'``,
or a launch ``prefix``). Linux threads inherit the policy of the thread that makes them,
so every thread of the node (the streaming thread, the executor, the recorder) then runs
above all ordinary processes, and none of them can be preempted by ordinary load while it
holds Python's global lock, which would hold up the streaming thread in turn. The ~/plan
helper process is the exception: its answers are heavy and may come at any rate, so it
goes back to ordinary scheduling (see :func:`normal_scheduling`). So does the planner
process of goals (:func:`ordinary`): at the stream's policy, its plans would take one of
the cores from the stream whenever it woke.

"""
import os

_RESET_ON_FORK = getattr(os, 'SCHED_RESET_ON_FORK', 0)
_NAMES = {getattr(os, name): name for name in ('SCHED_FIFO', 'SCHED_RR') if hasattr(os, name)}


def describe(pid=0):
    """
    Name the real-time policy and priority of thread `pid` (0: this one), if it has one.

    Returns
    -------
    str or None
        E.g. ``'SCHED_FIFO 50'``; None for ordinary scheduling or where the platform has
        no such policies.

    """
    if not hasattr(os, 'sched_getscheduler'):
        return None
    policy = os.sched_getscheduler(pid) & ~_RESET_ON_FORK
    if policy not in _NAMES:
        return None
    return f'{_NAMES[policy]} {os.sched_getparam(pid).sched_priority}'


def normal_scheduling():
    """
    Put every thread of this process at a real-time policy back to ordinary scheduling.

    And every one at a nice value below 0 at 0. Threads made later inherit it from the
    thread that makes them. Threads that imports have started already (numpy's BLAS pool,
    say) are changed too, where the platform lists them (/proc/self/task). Lowering one's
    own priority needs no privilege; a thread below ordinary scheduling (SCHED_IDLE,
    SCHED_BATCH, a nice value above 0) stays there, and so does one the platform refuses
    to change.

    Returns
    -------
    int
        How many threads changed.

    """
    if not hasattr(os, 'sched_getscheduler'):
        return 0
    try:
        threads = [int(tid) for tid in os.listdir('/proc/self/task')]
    except OSError:
        threads = [0]
    changed = 0
    for tid in threads:
        try:
            # Only from a real-time policy: a process started below ordinary scheduling
            # (SCHED_IDLE, SCHED_BATCH) stays there, where raising it takes a privilege.
            moved = os.sched_getscheduler(tid) & ~_RESET_ON_FORK in _NAMES
            if moved:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
            if os.getpriority(os.PRIO_PROCESS, tid) < 0:
                os.setpriority(os.PRIO_PROCESS, tid, 0)
                moved = True
        except ProcessLookupError:
            continue  # the thread has ended meanwhile
        except PermissionError:
            continue  # as it is: a platform that forbids even lowering one's priority
        changed += moved
    return changed


def ordinary(target, *args):
    """
    Call ``target(*args)`` at ordinary scheduling: a child process's target.

    The child inherits its parent's policy; it has imported `target`'s module under it
    by the time this runs.
    """
    normal_scheduling()
    return target(*args)
