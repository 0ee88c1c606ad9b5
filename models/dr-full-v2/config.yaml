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
    curiosity_strength: 0.02
    curiosity_learning_rate: 0.0003
    curiosity_enabled: true
    curiosity_encoding_size: 128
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
max_steps: 10000000
stop_at_steps: 0
reward_scale: 0.001
stage:
  window: 10000
  threshold: 5000.0
  count: 50
  single_stage: false
  promote: true
max_policy_lag: 2
checkpoint_every: 50
keep_checkpoints: 5
seed: 0
provenance:
  env:
    layout: original
    randomize_layout: false
    randomize_obstacles: false
    vehicle_randomization:
      lidar_noise_m: 0.05
      lidar_dropout: 0.03
      mass_jitter: 0.15
      rate_tau_s:
      - 0.03
      - 0.1
      latency_steps: 2
    randomize_mine: true
    randomization_ranges:
      length:
      - 22.0
      - 40.0
      width:
      - 7.0
      - 15.0
      height:
      - 3.2
      - 5.0
      fork_angle:
      - 35.0
      - 70.0
      target_angle:
      - 0.0
      - 12.0
      branch_width:
      - 4.5
      - 8.0
      branch_extra:
      - 2.0
      - 10.0
      victim_distance:
      - 5.5
      - 9.0
      pillars: &id001
      - 2
      - 6
      rocks: *id001
      uav_start_box:
      - - 2.0
        - 5.0
      - &id002
        - -2.0
        - 2.0
      - - 1.6
        - 2.4
      ugv_start_box:
      - - 1.0
        - 3.0
      - *id002
    envs: 16
    workers: 1
  stage:
    single_stage: false
    promote: true
    window: 10000
    threshold: 5000.0
    count: 50
  curiosity_enabled:
    uav: true
    ugv: true
  seed: 0
  max_steps: 10000000
  stop_at_steps: 0
  max_policy_lag: 2
  argv:
  - /work/main/learner/__main__.py
  - --local
  - --envs
  - '16'
  - --config
  - configs/paper.yaml
  - --layout
  - original
  - --randomize-mine
  - --randomize-vehicle
  - --resume
  - --run-id
  - dr-full-v2
  - --max-minutes
  - '14'
  - --no-tensorboard
  - --quiet
  versions:
    minesar: 0.1.0
    torch: 2.13.0+cpu
    pymunk: 7.3.1
    zenoh: 1.10.2
    numpy: 2.4.6
    pymavlink: 2.4.50
    python: 3.11.7
    git_commit: bd554c853df729a3972266141af5a2bae53ff6fb
