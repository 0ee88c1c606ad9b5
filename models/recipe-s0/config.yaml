agents:
  uav:
    learning_rate: 0.0003
    beta: 0.03
    epsilon: 0.2
    lambd: 0.95
    learning_rate_schedule: linear
    extrinsic_gamma: 0.99
    extrinsic_strength: 1.0
    curiosity_gamma: 0.99
    curiosity_strength: 1.0
    curiosity_learning_rate: 0.0003
    curiosity_enabled: true
    curiosity_encoding_size: 128
    curiosity_inputs: without_prev_action
    curiosity_normalize: true
    curiosity_schedule: linear
    beta_schedule: linear
    epsilon_schedule: linear
    buffer_size: 4096
    batch_size: 512
    num_epoch: 3
    time_horizon: 64
    hidden_units: 256
    num_layers: 2
    max_grad_norm: 0.5
    value_clip: true
    init_log_std: -1.0
    mirror_symmetric: true
  ugv:
    learning_rate: 0.0002
    beta: 0.03
    epsilon: 0.3
    lambd: 0.95
    learning_rate_schedule: linear
    extrinsic_gamma: 0.99
    extrinsic_strength: 1.0
    curiosity_gamma: 0.99
    curiosity_strength: 0.05
    curiosity_learning_rate: 0.0003
    curiosity_enabled: true
    curiosity_encoding_size: 128
    curiosity_inputs: observation
    curiosity_normalize: false
    curiosity_schedule: constant
    beta_schedule: linear
    epsilon_schedule: linear
    buffer_size: 4096
    batch_size: 512
    num_epoch: 3
    time_horizon: 64
    hidden_units: 256
    num_layers: 2
    max_grad_norm: 0.5
    value_clip: true
    init_log_std: -1.0
    mirror_symmetric: true
max_steps: 3000000
stop_at_steps: 0
reward_scale: 0.001
stage:
  window: 10000
  threshold: 5000.0
  count: 20
  single_stage: false
  promote: true
max_policy_lag: 2
checkpoint_every: 50
keep_checkpoints: 5
seed: 0
env:
  layout: original
  randomize: obstacles
  ranges:
    rocks:
    - 4
    - 8
  randomize_vehicle: false
  vehicle_ranges: {}
evaluation:
  every_steps: 100000
  episodes: 100
  layout: original
  seed: 1000000
  from_stage: 2
provenance:
  env:
    layout: original
    randomize: obstacles
    ranges:
      rocks:
      - 4
      - 8
    randomize_vehicle: false
    vehicle_ranges: {}
    randomize_layout: false
    randomize_obstacles: true
    randomize_mine: false
    randomization_ranges:
      pillars:
      - 2
      - 6
      rocks:
      - 4
      - 8
      victim_distance_jitter: 1.5
      uav_start_box:
      - - 2.0
        - 5.0
      - - -2.0
        - 2.0
      - - 1.6
        - 2.4
      ugv_start_box:
      - - 1.0
        - 3.0
      - - -2.0
        - 2.0
      start_yaw_deg: 0.0
      branch_obstacles:
      - 0
      - 0
    vehicle_randomization: null
  stage:
    single_stage: false
    promote: true
    window: 10000
    threshold: 5000.0
    count: 20
  curiosity_enabled:
    uav: true
    ugv: true
  seed: 0
  max_steps: 3000000
  stop_at_steps: 0
  max_policy_lag: 2
  argv:
  - /tmp/sweep-wt/learner/__main__.py
  - --config
  - /tmp/sweep-wt/runs/mirror-icm-s0.config.yaml
  - --run-id
  - mirror-icm-s0
  - --listen
  - tcp/127.0.0.1:51445
  - --seed
  - '0'
  versions:
    minesar: 0.1.0
    torch: 2.13.0+cpu
    pymunk: 7.3.1
    zenoh: 1.10.2
    numpy: 2.4.6
    pymavlink: 2.4.50
    python: 3.11.7
    git_commit: 9b757afd84e1203fa9339b192b601fcf27aef246
