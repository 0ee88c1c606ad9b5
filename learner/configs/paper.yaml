# MineSAR trainer config: the paper's Table "Hyperparameters used in Multi-stage RL".
# Keys marked "paper" are the table's values, exactly. Keys marked "ours" are not in the
# paper; the reason follows each. Read and checked by learner.config.load_config.

max_steps: 10000000        # ours: env steps; training stops there and lr/beta/epsilon decay linearly
                           # to it. The paper trains the UAV for 1e7 steps (Fig. 4, Fig. 5)
reward_scale: 0.001        # ours: multiplies both reward signals before value learning. The paper's
                           # rewards are O(10^4) and unnormalised; scaling both signals by one
                           # constant leaves the batch-normalised advantage, hence the policy
                           # gradient, unchanged and gives the value heads O(1..10) targets
seed: 0                    # ours
max_policy_lag: 2          # ours: drop segments more than 2 policy versions old (near on-policy)
checkpoint_every: 50       # ours: numbered checkpoint every 50 updates (latest.pt every update)
keep_checkpoints: 5        # ours: ML-Agents' keep_checkpoints default

env:                       # the world the run trains in (minesar.sim.env_config.EnvConfig)
  layout: original         # paper: the training environment (dimensions ours, docs/world.md)
  randomize: none          # the paper's Table III runs here train on the fixed layout; the paper's
                           # protocol (obstacles, victim, starts redrawn) is `randomize: obstacles`
  randomize_vehicle: false

stage:                     # Algorithm 1
  window: 10000            # paper: UAV env steps per window
  threshold: 5000.0        # paper: mean UAV return of a good window
  count: 50                # paper: consecutive good windows before stage 2
  single_stage: false      # ours: true trains both agents from the start (baseline)
  promote: true            # ours: false stays in stage 1 (UAV-only comparisons, the paper's Fig. 4)

agents:
  uav:
    learning_rate: 3.0e-4            # paper
    beta: 0.03                       # paper (entropy coefficient)
    epsilon: 0.2                     # paper (PPO clip; also the value clip)
    lambd: 0.95                      # paper
    learning_rate_schedule: linear   # paper
    extrinsic_gamma: 0.99            # paper
    extrinsic_strength: 1.0          # paper
    curiosity_gamma: 0.99            # paper
    curiosity_strength: 0.02         # paper
    curiosity_learning_rate: 3.0e-4  # paper
    curiosity_enabled: true          # ours: false = the paper's PPO2 baseline (no ICM)
    curiosity_encoding_size: 128     # paper (ICM encoder output)
    curiosity_inputs: observation    # ours: the whole observation, as ML-Agents. Its prev_action field lets
                                     # the inverse model read a off s', and the reward dies (docs/learning.md,
                                     # "The curiosity that was not there"); the recipe's UAV leaves it out
    curiosity_normalize: false       # ours: ML-Agents: the reward is strength x error (x reward_scale here)
    curiosity_schedule: constant     # ours: ML-Agents keeps the strength constant
    beta_schedule: linear            # ours: ML-Agents decays beta with the lr schedule
    epsilon_schedule: linear         # ours: ML-Agents decays epsilon with the lr schedule
    buffer_size: 4096                # ours: samples per update; smaller than ML-Agents' 10240 so a
                                     # 2-core machine updates every few thousand steps
    batch_size: 512                  # ours: 8 minibatches per epoch
    num_epoch: 3                     # ours: ML-Agents default
    time_horizon: 64                 # ours: ML-Agents default; segment length an actor sends
    hidden_units: 256                # paper (2 hidden layers of 256)
    num_layers: 2                    # paper
    max_grad_norm: 0.5               # ours: CleanRL
    value_clip: true                 # ours: ML-Agents clips the value change to epsilon per head
    init_log_std: -1.0               # ours: initial Gaussian std 0.37. ML-Agents 0.28 starts at std 1 but
                                     # clips samples to [-3, 3] and divides by 3, i.e. std 1/3 in action
                                     # units; std 1 here crashes every early episode (measured: 0% vs 55%
                                     # arrival after 230k steps, docs/results/stage1/README.md)
  ugv:
    learning_rate: 2.0e-4            # paper
    beta: 0.03                       # paper
    epsilon: 0.3                     # paper
    lambd: 0.95                      # paper
    learning_rate_schedule: linear   # paper
    extrinsic_gamma: 0.99            # paper
    extrinsic_strength: 1.0          # paper
    curiosity_gamma: 0.99            # paper
    curiosity_strength: 0.05         # paper
    curiosity_learning_rate: 3.0e-4  # paper
    curiosity_enabled: true          # ours (see uav)
    curiosity_encoding_size: 128     # paper
    curiosity_inputs: observation    # ours (see uav)
    curiosity_normalize: false       # ours (see uav)
    curiosity_schedule: constant     # ours (see uav)
    beta_schedule: linear            # ours (see uav)
    epsilon_schedule: linear         # ours
    buffer_size: 4096                # ours (see uav)
    batch_size: 512                  # ours
    num_epoch: 3                     # ours
    time_horizon: 64                 # ours
    hidden_units: 256                # paper
    num_layers: 2                    # paper
    max_grad_norm: 0.5               # ours
    value_clip: true                 # ours
