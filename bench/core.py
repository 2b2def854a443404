"""
Speed of the core against its peers (scipy, numpy-quaternion), printed as ratios.

Run: ./run bench core   (each figure is the best of several repeats, same process)
"""
import os
import resource
import subprocess
import sys
import time
import warnings

import numpy as np
import orient_traj as ot
from orient_traj import spline, trajectory
from orient_traj.interpolate import shortest_path, slerp_samples, squad_samples
import quaternion as npq
from scipy.spatial.transform import Rotation, RotationSpline, Slerp


def best(fn, repeat=7):
    """Return the best wall time of ``repeat`` calls of ``fn``, s."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def row(name, ours, peer, peer_name, target):
    """Print one comparison line."""
    ratio = peer / ours
    verdict = 'ok' if ratio >= target else 'BELOW TARGET'
    print(f'{name:<48} ours {ours * 1e3:8.2f} ms  {peer_name} {peer * 1e3:8.2f} ms  '
          f'ratio {ratio:6.2f}x (target >= {target}x) {verdict}')


def main():
    """Run every comparison."""
    load = ', '.join(f'{x:.2f}' for x in os.getloadavg())
    print(f'machine load (1, 5, 15 min): {load} on {os.cpu_count()} cores')
    rng = np.random.default_rng(7)
    keys = Rotation.random(2, random_state=3)
    q = keys.as_quat()
    n = 1_000_000
    s = np.linspace(0.0, 1.0, n)

    scipy_slerp = Slerp([0.0, 1.0], keys)
    scipy_time = best(lambda: scipy_slerp(s).as_quat())
    ours = best(lambda: slerp_samples(q, s))
    row('slerp, 1e6 samples (quaternions)', ours, scipy_time, 'scipy Slerp', 10)
    q0, q1 = npq.from_float_array(q[:, [3, 0, 1, 2]])
    row('slerp, 1e6 samples (quaternions)', ours,
        best(lambda: npq.slerp(q0, q1, 0.0, 1.0, s)), 'numpy-quaternion', 1.5)
    row('plan slerp, 1e6 samples (q, ω, α, j, V, metrics)',
        best(lambda: ot.plan(q[0], q[1], samples=n), repeat=5), scipy_time, 'scipy Slerp', 5)

    wkeys = Rotation.random(101, random_state=5).as_quat()
    wkeys *= np.sign(np.cumprod(np.sign(np.r_[1, np.einsum(
        'ij,ij->i', wkeys[1:], wkeys[:-1])])))[:, None]
    m = 200_000
    s2 = np.linspace(0.0, 1.0, m)
    t_in = np.linspace(0.0, 1.0, len(wkeys))
    wq = npq.from_float_array(wkeys[:, [3, 0, 1, 2]])
    npq_time = best(lambda: npq.squad(wq, t_in, s2))
    row('squad, 100 segments, 2e5 samples', best(lambda: squad_samples(wkeys, s2)), npq_time,
        'numpy-quaternion', 1)
    waypoints = list(wkeys[1:-1])
    row('plan squad, 100 segments, 2e5 samples (all)',
        best(lambda: ot.plan(wkeys[0], wkeys[-1], waypoints=waypoints, method='squad',
                             samples=m)), npq_time, 'numpy-quaternion', 1)

    # spline: C² through 101 keys (100 segments), with q, ω, α (and our jerk, V, metrics).
    def scipy_spline():
        spline = RotationSpline(t_in, Rotation.from_quat(wkeys))
        return spline(s2).as_quat(), spline(s2, 1), spline(s2, 2)

    row('plan spline, 100 segments, 2e5 samples (everything)',
        best(lambda: ot.plan(wkeys[0], wkeys[-1], waypoints=waypoints, method='spline',
                             samples=m), repeat=5),
        best(scipy_spline, repeat=5), 'scipy RotationSpline', 2)

    # The primitive a retarget calls: from a moving state to a goal, least time within
    # ω/α/jerk limits, at 1 kHz; the p99 of one call over random states and goals.
    print(moving_start(rng))
    print(replan_primitive(rng))
    print(fresh_moving_start())

    angles = rng.uniform(-np.pi, np.pi, (n, 3))
    angles[:, 1] = rng.uniform(0, np.pi, n)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        row('euler ZXZ -> matrix, 1e6 rotations',
            best(lambda: ot.from_quaternion(ot.to_quaternion('euler_ZXZ', angles), 'matrix'),
                 repeat=3),
            best(lambda: Rotation.from_euler('ZXZ', angles).as_matrix(), repeat=3), 'scipy', 1)


ARM = {'max_velocity': 3.0, 'max_acceleration': 10.0, 'max_jerk': 50.0}


def moving_cases(rng, calls):
    """Random goals from rest orientation, and start states (ω, α) within ARM's limits."""
    goals = Rotation.random(calls, random_state=11).as_quat()
    omega = rng.normal(size=(calls, 3))
    omega *= (rng.uniform(0, 2.5, calls) / np.linalg.norm(omega, axis=1))[:, None]
    alpha = rng.normal(size=(calls, 3))
    alpha *= (rng.uniform(0, 6, calls) / np.linalg.norm(alpha, axis=1))[:, None]
    return goals, omega, alpha


def _moving_plan(start, goal, velocity, acceleration, limits=ARM):
    """Plan the spline from a moving start to `goal` in least time at 1 kHz within `limits`."""
    return ot.plan(start, goal, method='spline', duration=None, rate=1000.0,
                   initial_velocity=velocity, initial_acceleration=acceleration, **limits)


def moving_start(rng, calls=400):
    """Time one least-time `plan` from a moving start over random cases: p50, p99, max."""
    arm = ARM
    goals, omega, alpha = moving_cases(rng, calls)
    start = np.array([0.0, 0.0, 0.0, 1.0])
    times, samples = [], []
    for goal, w0, a0 in zip(goals, omega, alpha):
        begin = time.perf_counter()
        traj = _moving_plan(start, goal, w0, a0, arm)
        times.append(time.perf_counter() - begin)
        samples.append(len(traj))
    p50, p99, top = np.percentile(times, [50, 99, 100]) * 1e3
    verdict = 'ok' if p99 <= 2.0 else 'ABOVE TARGET'
    return (f'{"plan spline from a moving start, least time, 1 kHz":<44} p50 {p50:.2f} ms  '
            f'p99 {p99:.2f} ms  max {top:.2f} ms over {calls} calls '
            f'({int(np.median(samples))} samples median) (target p99 <= 2 ms) {verdict}')


def _fresh_run(calls):
    """In a fresh process: time `calls` moving-start plans; print mean ms and faults a call."""
    goals, omega, alpha = moving_cases(np.random.default_rng(2026), calls)
    start = np.array([0.0, 0.0, 0.0, 1.0])
    _moving_plan(start, goals[0], omega[0], alpha[0])
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    begin = time.perf_counter()
    for goal, w0, a0 in zip(goals, omega, alpha):
        _moving_plan(start, goal, w0, a0)
    took = (time.perf_counter() - begin) / calls
    faults = (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults) / calls
    print(f'{took * 1e3:.2f} {faults:.1f}')


def fresh_moving_start(calls=400):
    """
    Time the moving start in a fresh process, glibc's heap as it comes and kept.

    Nothing larger planned first: glibc gives the top of its heap back after each plan, and
    the next faults it in again (README, A moving start).
    """
    lines = []
    for label, extra in (('as it comes', {}), ('MALLOC_TOP_PAD_=4194304', {
            'MALLOC_TOP_PAD_': '4194304'})):
        env = {name: value for name, value in os.environ.items()
               if not name.startswith('MALLOC_') and name != 'GLIBC_TUNABLES'}
        env.update(extra)
        code = f'from bench import core; core._fresh_run({int(calls)})'
        out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                             text=True,
                             cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        if out.returncode:
            raise RuntimeError(f'the fresh process failed ({out.returncode}): {out.stderr}')
        took, faults = out.stdout.split()[-2:]
        lines.append(f'  {label:<42} {took} ms a plan, {faults} page faults a plan')
    return '\n'.join(['moving start in a fresh process, glibc heap:'] + lines)


def replan_primitive(rng, calls=400, repeat=3):
    """
    Time what a replan calls before its first samples, over random cases: p50, p99, max.

    The path from the moving state, its least span at 1 kHz, the spline and its first 32
    samples (the best of ``repeat`` passes over the cases, each percentile), then one
    Spline.sample of 32 and of 64 samples.
    """
    goals, omega, alpha = moving_cases(rng, calls)
    start = np.array([0.0, 0.0, 0.0, 1.0])
    keys = [shortest_path(np.array([start, goal])) for goal in goals]
    u = np.arange(32) / 1000.0
    passes = []
    for _ in range(repeat):
        times = []
        for quats, w0, a0 in zip(keys, omega, alpha):
            begin = time.perf_counter()
            path = trajectory._Path('spline', 'linear', quats, None, None, ARM, (w0, a0))
            span, _ = path.least_time(1000.0)
            curve = spline.Spline(quats, span, prepared=path._chart())
            curve.sample(u)
            times.append(time.perf_counter() - begin)
        passes.append(np.percentile(times, [50, 99, 100]) * 1e3)
    p50, p99, top = np.min(passes, axis=0)
    verdict = 'ok' if p99 <= 0.7 else 'ABOVE TARGET'
    sampled = [best(lambda: curve.sample(np.arange(n) / 1000.0), repeat=200) * 1e3
               for n in (32, 64)]
    return (f'{"replan primitive: least span + first 32 samples":<44} p50 {p50:.2f} ms  '
            f'p99 {p99:.2f} ms  max {top:.2f} ms over {calls} calls (target p99 <= 0.7 ms) '
            f'{verdict}\n{"  Spline.sample, 32 and 64 samples":<44} {sampled[0]:.3f} ms  '
            f'{sampled[1]:.3f} ms (target well under 0.1 ms)')


if __name__ == '__main__':
    main()
