# orient_traj node parameters: the paper's Table 1 scenario (identity -> WUW goal).
#   orient_traj_node --ros-args --params-file config/default.yaml
# Orientation text is the call form of the README's Orientation text; no quotes needed in YAML.
orient_traj:
  ros__parameters:
    start: euler_WUW(0, 0, 0)
    goal: euler_WUW(0, 2.3562, -pi/2)
    # Orientations passed through in order, as a block list, e.g.
    #   waypoints:
    #     - rpy_deg(0, 0, 90)
    #     - axis_angle(1, 1, 0, pi/3)
    waypoints: []             # none (the node types this untyped empty list as strings)
    method: slerp             # lin_euler | lin_matrix | lerp | slerp | squad | spline
    profile: linear           # linear | cubic | quintic | trapezoidal | scurve
    duration: 3.0             # s: round(duration * rate) + 1 samples; 0: the least time
                              # that keeps the limits (needs one set)
    rate: 100.0               # Hz
    frame_id: world
    mode: once                # once | loop | pingpong
    autostart: false          # true: start a run at launch, else call ~/start
    euler_seq: ""             # lin_euler's sequence; empty: the one start/goal use, else xyz
    orthonormalize: false     # project non-orthonormal matrices instead of refusing them
    max_velocity: 0.0         # bound on |angular velocity|, rad/s; 0: unset
    max_acceleration: 0.0     # bound on |angular acceleration|, rad/s^2; 0: unset
    max_jerk: 0.0             # bound on |angular jerk|, rad/s^3; 0: unset
    record_dir: ""            # record each run as a bag under this directory; empty: off
