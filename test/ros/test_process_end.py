"""The node's process ends once its work has, even where the middleware's teardown hangs."""
import subprocess
import sys
import textwrap
import time


def python(code, timeout=20):
    """Run `code` in a fresh interpreter: (exit status, output, seconds it took)."""
    began = time.monotonic()
    done = subprocess.run([sys.executable, '-c', textwrap.dedent(code)], capture_output=True,
                          text=True, timeout=timeout)
    return done.returncode, done.stdout + done.stderr, time.monotonic() - began


def test_a_teardown_that_waits_on_a_lock_is_cut_with_where_each_thread_waited():
    status, out, took = python("""
        import threading
        from orient_traj.ros.ending import Deadline
        Deadline(0, 0.3, 10.0)
        threading.Event().wait()  # a teardown that never ends, Python's lock free
    """)
    assert status == 0, out
    assert out.count('\n') >= 2, out
    first = out.splitlines()[0]
    assert first == ('orient_traj: the process had not ended 0.3 s after its work: exiting '
                     'now; where each thread waited:'), out
    # faulthandler's stacks: the main thread's wait, at this line of the program.
    assert 'line 5 in <module>' in out, out
    assert 'Traceback' not in out
    assert took < 8.0, out


def test_a_teardown_that_holds_pythons_lock_is_cut_by_faulthandler_with_status_1():
    # A regular expression's backtracking keeps Python's lock all along: only faulthandler's
    # own thread can act.
    status, out, took = python("""
        import re
        from orient_traj.ros.ending import Deadline
        Deadline(0, 0.2, 0.6)
        re.match(r'(a+)+$', 'a' * 60 + 'b')
    """)
    assert status == 1, out
    assert 'Timeout (0:00:00.600000)!' in out, out
    assert 'line 5 in <module>' in out, out
    assert took < 8.0, out


def test_a_cancelled_deadline_does_nothing():
    status, out, _ = python("""
        import time
        from orient_traj.ros.ending import Deadline
        Deadline(0, 0.2, 0.4).cancel()
        with Deadline(0, 0.2, 0.4):
            pass
        time.sleep(1.0)
        print('still here')
    """)
    assert (status, out) == (0, 'still here\n')


def test_end_runs_exit_handlers_and_exits_without_the_interpreters_teardown():
    status, out, _ = python("""
        import atexit
        from orient_traj.ros.ending import end

        class Collected:
            def __del__(self):
                print('collected', flush=True)

        kept = Collected()  # collected at the interpreter's teardown, if it came
        atexit.register(print, 'exit handler ran')
        print('unflushed', end='')
        end(3)
    """)
    assert status == 3
    # What was written but not flushed is out too; nothing was collected.
    assert out == 'unflushedexit handler ran\n'
