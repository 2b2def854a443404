"""
Speed of the core against its peers (scipy, numpy-quaternion), printed as ratios.

Run: ./run bench core   (each figure is the best of several repeats, same process)
"""
import time
import warnings

import numpy as np
import orient_traj as ot
from orient_traj.interpolate import slerp_samples, squad_samples
import quaternion as npq
from scipy.spatial.transform import Rotation, Slerp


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
    print(f'{name:<44} ours {ours * 1e3:8.2f} ms  {peer_name} {peer * 1e3:8.2f} ms  '
          f'ratio {ratio:6.2f}x (target >= {target}x) {verdict}')


def main():
    """Run every comparison."""
    rng = np.random.default_rng(7)
    keys = Rotation.random(2, random_state=3)
    q = keys.as_quat()
    n = 1_000_000
    s = np.linspace(0.0, 1.0, n)

    scipy_slerp = Slerp([0.0, 1.0], keys)
    ours = best(lambda: slerp_samples(q, s))
    row('slerp, 1e6 samples (quaternions)', ours, best(lambda: scipy_slerp(s).as_quat()),
        'scipy Slerp', 10)
    q0, q1 = npq.from_float_array(q[:, [3, 0, 1, 2]])
    row('slerp, 1e6 samples (quaternions)', ours,
        best(lambda: npq.slerp(q0, q1, 0.0, 1.0, s)), 'numpy-quaternion', 1.5)
    full = best(lambda: ot.plan(q[0], q[1], samples=n), repeat=3)
    row('plan slerp, 1e6 samples (+ω, α, V, metrics)', full,
        best(lambda: scipy_slerp(s).as_quat()), 'scipy Slerp', 1)

    wkeys = Rotation.random(101, random_state=5).as_quat()
    wkeys *= np.sign(np.cumprod(np.sign(np.r_[1, np.einsum(
        'ij,ij->i', wkeys[1:], wkeys[:-1])])))[:, None]
    m = 200_000
    s2 = np.linspace(0.0, 1.0, m)
    t_in = np.linspace(0.0, 1.0, len(wkeys))
    wq = npq.from_float_array(wkeys[:, [3, 0, 1, 2]])
    row('squad, 100 segments, 2e5 samples', best(lambda: squad_samples(wkeys, s2)),
        best(lambda: npq.squad(wq, t_in, s2)), 'numpy-quaternion', 1)

    angles = rng.uniform(-np.pi, np.pi, (n, 3))
    angles[:, 1] = rng.uniform(0, np.pi, n)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        row('euler ZXZ -> matrix, 1e6 rotations',
            best(lambda: ot.from_quaternion(ot.to_quaternion('euler_ZXZ', angles), 'matrix'),
                 repeat=3),
            best(lambda: Rotation.from_euler('ZXZ', angles).as_matrix(), repeat=3), 'scipy', 1)


if __name__ == '__main__':
    main()
