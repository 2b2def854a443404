"""What a plan reports besides its samples: positions, the paper's V, and the metrics."""
import numpy as np

# Rows per block of the passes below: a block's squares stay in the cache, and each column
# is added as a whole row of the block (numpy is slow along a short last axis).
_BLOCK = 16384


def _blocks(count):
    return [slice(start, min(start + _BLOCK, count)) for start in range(0, count, _BLOCK)]


def _squares(a, out):
    """Write the squared norms of the rows of ``a`` (B, k) into ``out`` (B,)."""
    square = a * a
    if a.shape[1] == 1:
        np.copyto(out, square[:, 0])
        return out
    np.add(square[:, 0], square[:, 1], out=out)
    for column in range(2, a.shape[1]):
        out += square[:, column]
    return out


def norms(a):
    """Euclidean norms of the rows of ``a`` (N, k)."""
    a = np.asarray(a, dtype=float)
    out = np.empty(len(a))
    for block in _blocks(len(a)):
        _squares(a[block], out[block])
    return np.sqrt(out, out=out)


def peak_norm(a):
    """Return the largest Euclidean norm of the rows of ``a`` (N, k), N > 0: max(norms(a))."""
    a = np.asarray(a, dtype=float)
    buffer = np.empty(min(len(a), _BLOCK))
    peak = 0.0
    for block in _blocks(len(a)):
        # A block of zeros (α and j of a steady slerp) is told by one pass, no squares.
        if a[block].any():
            peak = np.maximum(peak, _squares(a[block], buffer[:block.stop - block.start]).max())
    # √ is monotone and correctly rounded: the root of the largest square is the largest norm.
    return float(np.sqrt(peak))


def normalize(q):
    """Divide the rows of ``q`` (N, k) by their norms, in place; return ``q``."""
    buffer = np.empty((min(len(q), _BLOCK), 1))
    for block in _blocks(len(q)):
        norm = buffer[:block.stop - block.start]
        np.sqrt(_squares(q[block], norm[:, 0]), out=norm[:, 0])
        q[block] /= norm
    return q


def _chords(q):
    """‖q_(i+1) − q_i‖ of consecutive rows (N-1,), without the (N-1, k) differences."""
    out = np.empty(max(len(q) - 1, 0))
    for block in _blocks(len(out)):
        _squares(q[block.start + 1:block.stop + 1] - q[block], out[block])
    return np.sqrt(out, out=out)


def segment_angles(keys):
    """
    Rotation angles between consecutive unit quaternions (K, 4) -> (K-1,), rad.

    θ = 4·atan2(‖b − a‖, ‖b + a‖) with b on a's side (q and −q are one rotation): exact to
    rounding at every angle, without the relative quaternion's product.
    """
    a, b = keys[:-1], keys[1:]
    side = np.where(np.einsum('ij,ij->i', a, b) < 0, -1.0, 1.0)[:, None]
    b = b * side
    return 4 * np.arctan2(np.linalg.norm(b - a, axis=-1), np.linalg.norm(b + a, axis=-1))


def chordal_speed(quaternions, chords=None):
    """Compute the paper's V per sample: mean ‖q_i − q_j‖ over its neighbours j."""
    d = _chords(np.asarray(quaternions, dtype=float)) if chords is None else chords
    if d.size == 0:
        return np.zeros(len(quaternions))
    speed = np.empty(len(d) + 1)
    speed[0], speed[-1] = d[0], d[-1]
    np.add(d[:-1], d[1:], out=speed[1:-1])
    speed[1:-1] /= 2
    return speed


def spread(speed):
    """Max/min of V over the interior samples (1 for no motion, inf if it stops)."""
    inner = speed[1:-1] if len(speed) > 2 else speed
    top, bottom = float(inner.max()), float(inner.min())
    if top <= 1e-12:
        return 1.0  # no motion (start = goal): a constant speed of zero
    return top / bottom if bottom > 0 else float('inf')


def positions(key_positions, seg, h):
    """
    Positions linear between the keys' (K, 3), at segment ``seg`` and local parameter ``h``.

    The weighted mean, clipped to its ends: finite whatever finite positions the keys have
    (a + h·(b − a) overflows for a = −b = 1e308).
    """
    a, b = key_positions[seg], key_positions[seg + 1]
    with np.errstate(over='ignore'):
        return np.clip((1 - h[:, None]) * a + h[:, None] * b, np.minimum(a, b),
                       np.maximum(a, b))


def summarize(keys, q, omega, alpha, jerk, defect=None, peaks=None):
    """
    Return the paper's V per sample and the plan's metrics.

    Parameters
    ----------
    keys : ndarray, shape (K, 4)
        The keys as interpolated.
    q : ndarray, shape (N, 4)
        Unit quaternions of the samples.
    omega, alpha, jerk : ndarray, shape (N, 3)
        ω, α and j of the samples.
    defect : ndarray, shape (N,), optional
        ``lin_matrix``'s orthonormality defect per sample.
    peaks : sequence of 3 float, optional
        The largest ‖ω‖, ‖α‖, ‖j‖, if they are known already.

    Returns
    -------
    speed : ndarray, shape (N,)
    metrics : dict
        As :class:`~orient_traj.trajectory.Trajectory` documents them.

    """
    speed, path_angle = _speed_and_path(q)
    if peaks is None:
        peaks = [peak_norm(x) for x in (omega, alpha, jerk)]
    metrics = {
        'path_angle': path_angle,
        'direct_angle': float(segment_angles(keys[[0, -1]])[0]),
        'max_angular_velocity': peaks[0],
        'max_angular_acceleration': peaks[1],
        'max_angular_jerk': peaks[2],
        'speed_spread': spread(speed),
        'orthonormality_defect': float(defect.max()) if defect is not None else 0.0,
    }
    return speed, metrics


def _speed_and_path(q):
    """
    Return the paper's V per sample and the angle travelled, from the chords, by blocks.

    Unit quaternions θ apart (as rotations) are 2·sin(θ/4) apart as 4-vectors: the path
    angle is Σ 4·asin(chord/2).
    """
    if len(q) < 2:
        return np.zeros(len(q)), 0.0
    # The chords go into speed[1:], then become the means of neighbours in place.
    speed = np.empty(len(q))
    chords = speed[1:]
    path_angle = 0.0
    for block in _blocks(len(chords)):
        chord = chords[block]
        np.sqrt(_squares(q[block.start + 1:block.stop + 1] - q[block], chord), out=chord)
        half = np.minimum(chord * 0.5, 1.0)
        path_angle += 4 * float(np.arcsin(half, out=half).sum())
    speed[0] = speed[1]
    np.add(speed[1:-1], speed[2:], out=speed[1:-1])
    speed[1:-1] /= 2
    return speed, path_angle
