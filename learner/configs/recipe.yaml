# The MineSAR recipe: what scripts/launch_local.sh trains when given no config. The paper's
# hyperparameters (configs/paper.yaml; every key left out here takes the paper's value, see
# learner/config.py) under the paper's training protocol, with the changes below. Each change
# says why; docs/learning.md has the ablation that measures it.

# ours: the schedules (learning rate, entropy coefficient, clip range) decay linearly over the
# run's own budget, so the policy settles by the end instead of stopping halfway down the
# paper's 1e7 schedule (paper-protocol-v2 vs v1: complex 88.8 % vs 70.0 %, docs/results/generalisation/README.md)
max_steps: 3000000

# the paper's protocol: train on the original geometry only, with obstacles, victim distance and
# start poses redrawn every episode; complex is never trained on. Ours: wider ranges than the
# first jitter (2-6 pillars and rocks, starts within +-2 m, victim +-1.5 m), so the UAV meets more
# obstacle arrangements and start offsets of the one geometry it trains in.
env:
  layout: original
  randomize: obstacles
  ranges:
    pillars: [3, 8]
    rocks: [2, 8]
    victim_distance_jitter: 2.5
    uav_start_box: [[2.0, 5.0], [-3.0, 3.0], [1.2, 2.8]]   # x, y, altitude (m)
    ugv_start_box: [[1.0, 3.0], [-3.0, 3.0]]               # x, y (m)
  randomize_vehicle: false

stage:
  # Algorithm 1's gate, shortened: 20 consecutive good windows of 10,000 UAV steps (the paper: 50).
  # The paper's 500 k steps of proof cost a third of a 1.5 M run before the UGV starts learning;
  # 200 k steps still span hundreds of episodes on redrawn worlds.
  count: 20

# ours: the run evaluates itself (learner/periodic_eval.py): every 100 k env steps from stage 2 on,
# 100 deterministic episodes on the fixed original layout in a niced process; eval/* in metrics.jsonl
evaluation:
  every_steps: 100000
  episodes: 100
  layout: original
