# The MineSAR recipe: what scripts/launch_local.sh trains when given no config. The paper's
# hyperparameters (configs/paper.yaml; every key left out here takes the paper's value, see
# learner/config.py) under the paper's training protocol, with the changes below. Each change
# says why; docs/learning.md has the ablation that measures it.

# ours: the schedules (learning rate, entropy coefficient, clip range) decay linearly over the
# run's own budget, so the policy settles by the end instead of stopping halfway down the
# paper's 1e7 schedule (paper-protocol-v2 vs v1: complex 88.8 % vs 70.0 %, docs/results/generalisation/README.md)
max_steps: 3000000

# the paper's protocol: train on the original geometry only, with obstacles (2-6 pillars and 2-6
# rocks), victim distance (+-1.5 m) and start poses (+-2 m, UAV altitude 1.6-2.4 m) redrawn every
# episode (minesar.sim.layout.jitter_layout's ranges); complex is never trained on. Wider ranges
# (3-8 pillars, 2-8 rocks, +-3 m starts, +-2.5 m victim) were the first recipe: on seeds 0 and 2
# they did worse on complex (47.5 % and 35.8 % against 88.8 % and 46.8 %; docs/learning.md), so
# they are an ablation variant now (experiments/recipe_plan.py "wide-ranges"), not the default.
#
# ours: 4-8 rocks per episode instead of the protocol's 2-6 (the generator places what fits). The
# policies trained on 2-6 rocks fail on complex mostly because the UGV hits a rock
# (experiments.collision_sites: 37 % of seed 0's complex episodes end at one rock); rocks block only
# the UGV, so more of them teach it to steer round them. On seeds 0 and 1, complex went from 67.6 %
# (2-6 rocks, seed 0) to 99.8 % and 90.2 % (docs/learning.md; ablation "protocol-rocks"). Still the
# original geometry: the tunnels, fork and branches are the paper's.
env:
  layout: original
  randomize: obstacles
  randomize_vehicle: false
  ranges:
    rocks: [4, 8]

stage:
  # Algorithm 1's gate, shortened: 20 consecutive good windows of 10,000 UAV steps (the paper: 50).
  # The paper's 500 k steps of proof cost a third of a 1.5 M run before the UGV starts learning;
  # 200 k steps still span hundreds of episodes on redrawn worlds.
  count: 20

# ours (the fourth recipe, adopted in session 20 from candidate mirror-icm; docs/learning.md "The
# fourth recipe"): two changes that act on the seeds the third recipe (this file without them) lost:
# it met the goal on 7 of 10 seeds, and its misses were a UAV that never got through stage 1
# (seed 9) and a UAV that took one side of complex's wide tunnel whichever branch held the victim
# (seeds 3 and 4).
# - mirror-equivariant policies for both vehicles (minesar.sim.mirror): every training world is as
#   likely as its mirror image, so the policy is built to act on a mirrored world with the mirrored
#   action. It cannot prefer a side or a branch it has no reason for. No new weights, no new cost.
# - the UAV's ICM made to work (docs/learning.md "The curiosity that was not there"). Its observation
#   ends with its previous action, which the paper's ICM fed to the inverse model, so the inverse
#   model read a off s' and the forward model's error (the reward) died within the first updates.
#   Without that field, with the reward divided by its return's std (Burda et al. 2018) at strength
#   1.0 in the value heads' units and decaying linearly to 0 over the run, it got stage 1 through on
#   every seed it ran. Mirror alone left seed 4 hovering in stage 1; this alone left complex's fork
#   to chance (live-icm: 2 of 5).
# The UGV's curiosity stays the paper's: the misses were the UAV's, and the one candidate that made
# the UGV's work too (late-history-live-icm) met the goal on 1 of 3 seeds.
agents:
  uav:
    mirror_symmetric: true
    curiosity_inputs: without_prev_action
    curiosity_normalize: true
    curiosity_strength: 1.0
    curiosity_schedule: linear
  ugv:
    mirror_symmetric: true

# ours: the run evaluates itself (learner/periodic_eval.py): every 100 k env steps from stage 2 on,
# 100 deterministic episodes on the fixed original layout in a niced process; eval/* in metrics.jsonl
evaluation:
  every_steps: 100000
  episodes: 100
  layout: original
