# The exploration-hard world (builtin `hard`): original.yaml with the UAV starting at 1.5 m
# instead of 2 m (the same as ablation-low-start.yaml, whose runs are in docs/results/stage1/README.md).
# From the fork centre at 1.5 m no down beam reaches either victim place at any yaw, so the
# UAV cannot tell the victim's branch from there: it has to climb or fly into a branch
# (exploration). minesar.sim.visibility checks this; tests/sim/test_hard_worlds.py asserts it.
name: hard
tunnel_length: 30.0
tunnel_width: 8.0
tunnel_height: 4.0
fork_angle_deg: 60.0
branch_length: 16.0
branch_width: 6.0
wall_thickness: 0.2
victim_distance: 6.5
target_angle_deg: 4.0
victim_radius: 0.6
victim_height: 1.0
theta_1: 1.5
theta_2: 4.0
time_limit_s: 60.0
control_hz: 10.0
ugv_start: [2.0, 0.0]
uav_start: [3.0, 0.0, 1.5]   # below the height from which the fork centre shows both victim places
start_jitter: 0.3
uav_forward_range: 10.0
uav_down_range: 12.0
down_beam_tilt_deg: 15.0
ugv_lidar_range: 10.0
ugv_lidar_height: 0.3
obstacles:
  # pillars reach the ceiling: both vehicles go around
  - {kind: pillar, x: 8.0,  y: -1.5, radius: 0.6, height: 4.0}
  - {kind: pillar, x: 13.0, y: 2.0,  radius: 0.6, height: 4.0}
  - {kind: pillar, x: 18.0, y: -2.0, radius: 0.7, height: 4.0}
  - {kind: pillar, x: 23.0, y: 1.0,  radius: 0.6, height: 4.0}
  # rocks block the UGV; the UAV passes over them above their height
  - {kind: rock, x: 10.5, y: 2.2,  radius: 0.7, height: 0.6}
  - {kind: rock, x: 15.5, y: -1.0, radius: 0.6, height: 0.7}
  - {kind: rock, x: 20.5, y: 2.5,  radius: 0.6, height: 0.5}
  - {kind: rock, x: 25.5, y: -2.3, radius: 0.7, height: 0.8}
