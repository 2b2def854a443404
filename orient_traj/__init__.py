"""orient_traj: orientation trajectories from any representation (pure numpy API)."""
