# The complex counterpart of `hard` (builtin `hard-complex`): complex.yaml's geometry (width 15 m,
# fork 40 degrees, other obstacles, another target angle) with hard.yaml's low start (1.5 m).
# Evaluation only: a policy trained on `hard` is tested here, never trained here.
name: hard-complex
tunnel_length: 30.0
tunnel_width: 15.0
tunnel_height: 4.0
fork_angle_deg: 40.0
branch_length: 22.0
branch_width: 6.0
wall_thickness: 0.2
victim_distance: 8.0
target_angle_deg: 10.0
victim_radius: 0.6
victim_height: 1.0
theta_1: 1.5
theta_2: 4.0
time_limit_s: 60.0
control_hz: 10.0
ugv_start: [2.0, 0.0]
uav_start: [3.0, 0.0, 1.5]   # as in hard.yaml: no down beam reaches a victim place from the fork centre
start_jitter: 0.3
uav_forward_range: 10.0
uav_down_range: 12.0
down_beam_tilt_deg: 15.0
ugv_lidar_range: 10.0
ugv_lidar_height: 0.3
obstacles:
  - {kind: pillar, x: 7.0,  y: 1.5,  radius: 0.7, height: 4.0}
  - {kind: pillar, x: 11.0, y: -3.5, radius: 0.8, height: 4.0}
  - {kind: pillar, x: 15.0, y: 3.0,  radius: 0.6, height: 4.0}
  - {kind: pillar, x: 19.5, y: -1.0, radius: 0.7, height: 4.0}
  - {kind: pillar, x: 24.0, y: 4.5,  radius: 0.6, height: 4.0}
  - {kind: rock, x: 9.0,  y: -1.0, radius: 0.8, height: 0.7}
  - {kind: rock, x: 13.0, y: 5.0,  radius: 0.7, height: 0.6}
  - {kind: rock, x: 17.0, y: -5.0, radius: 0.6, height: 0.8}
  - {kind: rock, x: 22.0, y: 2.0,  radius: 0.7, height: 0.5}
  - {kind: rock, x: 26.0, y: -3.0, radius: 0.8, height: 0.7}
