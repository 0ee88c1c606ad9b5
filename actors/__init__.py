"""Actor processes: envs + batched inference, trajectories out over Zenoh."""
