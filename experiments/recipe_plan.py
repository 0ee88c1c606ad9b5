"""The recipe's seed sweep and ablations, as data (`experiments.recipe_seeds` runs it).

Every run is the main job (``scripts/launch_local.sh``: the learner service and its actors
over Zenoh) on ``learner/configs/recipe.yaml`` with one variant's overrides applied, for a
budget of ``max_steps`` env steps, then 1000 deterministic episodes each on ``original`` and
``complex`` (``python -m minesar.eval --seed 0``). A variant names what it changes from the
recipe, so the ablation table reads "the recipe without X".
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Variant:
    name: str
    label: str                       # the table's row name
    overrides: dict[str, Any]        # dotted config keys -> values, applied over recipe.yaml
    seeds: tuple[int, ...]
    launch_args: tuple[str, ...] = field(default=())  # extra scripts/launch_local.sh options
    # the variant it is measured against on the same seeds: the recipe it changed when it ran (a
    # variant that ran over an earlier recipe keeps that recipe's seeds as its yardstick)
    baseline: str = "recipe"


# the UAV's curiosity made to work (candidate live-icm, below, says why)
LIVE_UAV_ICM: dict[str, Any] = {
    "agents.uav.curiosity_inputs": "without_prev_action", "agents.uav.curiosity_normalize": True,
    "agents.uav.curiosity_strength": 1.0, "agents.uav.curiosity_schedule": "linear"}
# the UGV's curiosity made to work the same way: its observation ends with its previous action too
# (one-hot), which the inverse model reads off s' (docs/learning.md "The curiosity that was not there")
LIVE_UGV_ICM: dict[str, Any] = {k.replace("agents.uav.", "agents.ugv."): v for k, v in LIVE_UAV_ICM.items()}
# the third recipe, what recipe.yaml was until session 20: the fourth recipe's two changes taken back
# (no mirror, the UAV's curiosity as the paper's). Every variant that ran on the third recipe says so
# with these first, so its committed results are what it trains today
# (tests/experiments/test_experiments_recipe.py holds every result to that)
THIRD_RECIPE: dict[str, Any] = {
    "agents.uav.mirror_symmetric": False, "agents.ugv.mirror_symmetric": False,
    "agents.uav.curiosity_inputs": "observation", "agents.uav.curiosity_normalize": False,
    "agents.uav.curiosity_strength": 0.02, "agents.uav.curiosity_schedule": "constant"}
# history-deep-icm with the history switched on at promotion (candidate late-history-deep-icm)
LATE_HISTORY_DEEP_ICM: dict[str, Any] = {
    "env.ranges.victim_distance_jitter": 5.5, "env.uav_history_steps": [0, 10, 20, 40],
    "env.uav_history_from_stage": 2, **LIVE_UAV_ICM}
# the position estimates' origin redrawn, every other vehicle range nominal (candidate frame-offset)
FRAME_OFFSET: dict[str, Any] = {
    "env.randomize_vehicle": True,
    "env.vehicle_ranges": {"lidar_noise_m": 0.0, "lidar_dropout": 0.0, "mass_jitter": 0.0,
                           "rate_tau_s": [0.05, 0.05], "latency_steps": 0, "position_offset_m": [2.0, 2.0]}}


VARIANTS: tuple[Variant, ...] = (
    # the fourth recipe (session 20). Its runs ran as the candidate mirror-icm (run ids mirror-icm-sN,
    # none shared with the third recipe's recipe-sN), whose config is the recipe's key for key (seed
    # order fixed before any seed ran: the mirror's stage-1 miss 4, the third recipe's misses 9, 3,
    # then 0, 1, 2, 5, 6, 7, 8)
    Variant("recipe", "PPO2-ICM, MineSAR recipe", {}, (4, 9, 3, 0, 1, 2, 5, 6, 7, 8)),
    # PPO2 without ICM on the fourth recipe. Named apart from the third recipe's no-icm runs, whose run
    # ids (no-icm-sN) their results keep
    Variant("recipe-no-icm", "PPO2 without ICM, same recipe",
            {"agents.uav.curiosity_enabled": False, "agents.ugv.curiosity_enabled": False}, (0, 1, 2)),
    # ablations of the fourth recipe: one of its two changes taken back. Both ran as candidates on the
    # third recipe before the other change joined them, and keep the candidates' names.
    # live-icm (session 10): the UAV's curiosity made to work (docs/learning.md "The curiosity that was
    # not there"): its ICM without the prev_action field (which let the inverse model read a off s'
    # and killed the reward), the reward divided by its return's std (Burda et al. 2018) at strength
    # 1.0 in the value heads' units (about a tenth of the extrinsic advantage's std), decaying to 0
    # over the run. It got stage 1 through on all five of its seeds and lost complex at the fork
    Variant("live-icm", "recipe without the mirror (the third recipe + the UAV's curiosity made to work)",
            {"agents.uav.mirror_symmetric": False, "agents.ugv.mirror_symmetric": False}, tuple(range(10))),
    # mirror (session 19; minesar.sim.mirror, docs/learning.md "Mirror symmetry"): every training
    # world is as likely as its mirror image, and the failures are asymmetries the worlds do not ask
    # for: stage 1's one-branch mode and, on complex, the UAV flying one side of the wide tunnel
    # whichever branch holds the victim. A policy built to be equivariant cannot prefer a side it has
    # no reason for. Seed order fixed before any seed ran: the third recipe's misses (9, 4, 3), then the rest
    Variant("mirror", "recipe, the UAV's curiosity as the paper's (the third recipe + the mirror)",
            {k: v for k, v in THIRD_RECIPE.items() if k.startswith("agents.uav.curiosity")},
            (9, 4, 3, 0, 1, 2, 5, 6, 7, 8)),
    # the third recipe (recipe.yaml until session 20) and its PPO2 without ICM: 7 of 10 seeds met the goal
    Variant("third-recipe", "the third recipe (no mirror, the UAV's curiosity as the paper's)",
            THIRD_RECIPE, tuple(range(10))),
    Variant("third-recipe-no-icm", "PPO2 without ICM, the third recipe",
            {**THIRD_RECIPE, "agents.uav.curiosity_enabled": False, "agents.ugv.curiosity_enabled": False}, (0, 1, 2),
            baseline="third-recipe"),
    # ablations of the third recipe: one of its changes taken back (each is in the fourth recipe too)
    Variant("paper-gate", "third recipe, Algorithm 1's gate of 50 windows", {**THIRD_RECIPE, "stage.count": 50},
            tuple(range(5)), baseline="third-recipe"),
    Variant("wide-ranges", "third recipe, wider obstacle and start ranges (the first recipe)",
            {**THIRD_RECIPE, "env.ranges": {"pillars": [3, 8], "rocks": [2, 8], "victim_distance_jitter": 2.5,
                                            "uav_start_box": [[2.0, 5.0], [-3.0, 3.0], [1.2, 2.8]],
                                            "ugv_start_box": [[1.0, 3.0], [-3.0, 3.0]]}},
            tuple(range(5)), baseline="third-recipe"),
    Variant("paper-schedule", "third recipe, schedules over the paper's 1e7 steps",
            {**THIRD_RECIPE, "max_steps": 10_000_000}, tuple(range(5)), baseline="third-recipe"),
    # 4-8 rocks became the recipe (learner/configs/recipe.yaml says why): this is the recipe before
    # it, with the protocol's 2-6 rocks
    Variant("protocol-rocks", "third recipe, the protocol's 2-6 rocks (the second recipe)",
            {**THIRD_RECIPE, "env.ranges.rocks": [2, 6]}, tuple(range(5)), baseline="third-recipe"),
    # candidates: the recipe with one change added. start-yaw ran on the second recipe (2-6 rocks),
    # before 4-8 rocks were adopted; yaw-rocks is start headings on the recipe as it is now
    Variant("start-yaw", "second recipe (2-6 rocks) + start headings redrawn (+-30 deg)",
            {**THIRD_RECIPE, "env.ranges": {"start_yaw_deg": 30.0, "rocks": [2, 6]}}, tuple(range(5)),
            baseline="protocol-rocks"),
    Variant("yaw-rocks", "third recipe + start headings redrawn (+-30 deg)",
            {**THIRD_RECIPE, "env.ranges.start_yaw_deg": 30.0}, tuple(range(5)), baseline="third-recipe"),
    # larger batches, the practitioners' lever when seeds disagree: ML-Agents' PPO defaults, which the
    # paper's ML-Agents 0.28 ran (buffer 10240 samples per update, minibatch 1024; the recipe's 4096 /
    # 512 were sized for updates every few thousand steps on 2 cores). 2.5 x fewer updates, each on
    # 2.5 x the samples: lower-variance advantages (normalised over the buffer) and gradients.
    # Stopped after its first two seeds, both misses (docs/learning.md, session 11): stage 1 took
    # 2.4-2.5 M env steps, leaving the UGV 0.5 M
    Variant("ml-agents-batch", "third recipe + ML-Agents' batch sizes (buffer 10240, minibatch 1024)",
            {**THIRD_RECIPE, "agents.uav.buffer_size": 10240, "agents.uav.batch_size": 1024,
             "agents.ugv.buffer_size": 10240, "agents.ugv.batch_size": 1024}, (9, 4, 3, 0, 1, 2, 5, 6, 7, 8),
            baseline="third-recipe"),
    # the frame the positions are read in, redrawn: both vehicles' position estimates shifted by one
    # offset per episode (x and y uniform in +-2 m; minesar.sim.vehicle_noise position_offset_m), every
    # other vehicle range nominal. Both observations carry the vehicle's world position, which only
    # original's geometry gives a meaning; a policy that steers by it flies original's lines on
    # complex's twice-as-wide tunnel (docs/learning.md, session 10: the UAV on one side of it). With
    # the origin redrawn, where the walls are is told by the lidar alone. The geometry is original's,
    # and a real vehicle's LOCAL_POSITION_NED origin is wherever its estimator started
    Variant("frame-offset", "third recipe + the position estimates' origin redrawn (+-2 m)",
            {**THIRD_RECIPE, **FRAME_OFFSET}, (9, 4, 3, 0, 1, 2, 5, 6, 7, 8), baseline="third-recipe"),
    # frame-offset with the UAV's curiosity of live-icm, which got stage 1 through on all five of its
    # seeds (the recipe's seed 9 included) and lost complex at the wide fork
    Variant("frame-offset-icm", "third recipe + the origin redrawn (+-2 m) + the UAV's curiosity made to work",
            {**THIRD_RECIPE, **FRAME_OFFSET, **LIVE_UAV_ICM}, (9, 4, 3, 0, 1, 2, 5, 6, 7, 8), baseline="third-recipe"),
    # the victim anywhere from its branch's mouth to 12 m down it (the protocol's +-1.5 m around 6.5 m
    # widened to +-5.5 m; jitter_layout keeps it inside the branch, so 3.6-12 m). On original the UAV
    # sees both victim places from the fork (the layout's own note), so it never has to choose a branch,
    # look, and turn back; complex asks exactly that, and its outcome swings between neighbouring
    # checkpoints as the UAV's choice at the fork flips (docs/learning.md, session 12). A victim past
    # 8 m cannot be seen from the fork: the UAV must search a branch and come back out of the wrong one.
    # Stopped after eight seeds (session 13): 5 of 8 met the goal, the recipe's count on the same seeds;
    # it fixed the recipe's misses 9, 4, 3 and missed on 1, 5, 6 (docs/learning.md "Deep victims")
    Variant("deep-victim", "third recipe + the victim 3.6-12 m down its branch (protocol: 5-8 m)",
            {**THIRD_RECIPE, "env.ranges.victim_distance_jitter": 5.5}, (9, 4, 3, 0, 1, 2, 5, 6, 7, 8),
            baseline="third-recipe"),
    # every complex miss so far is a collision where original's training worlds never put an
    # obstacle: the UAV on the divider apex or a branch wall, a pillar or rock at the fork
    # (collision_sites). The tunnel generator keeps the fork and the branches clear, so the policy
    # can fly them by position. 1-4 more obstacles at the fork and in the branches
    # (layout._branch_obstacles) make it steer there by its beams. Still the original geometry, and
    # the protocol's obstacles redrawn; the seed order is deep-victim's (the recipe's misses first)
    Variant("branch-obstacles", "third recipe + 1-4 obstacles at the fork and in the branches",
            {**THIRD_RECIPE, "env.ranges.branch_obstacles": [1, 4]}, (9, 4, 3, 0, 1, 2, 5, 6, 7, 8),
            baseline="third-recipe"),
    # observation history over deep victims (docs/learning.md, "Observation history"): the UAV
    # also sees the frames of 1, 2 and 4 s ago (minesar.sim.history), so it can remember having
    # looked down a branch, and deep victims (deep-victim, above) make it look and come back. The
    # most-missed complex failure (the UAV short: it takes one branch whatever the draw) is what
    # both act on. Seed order fixed before any seed ran: deep-victim's misses (1, 5, 6) first, then
    # the recipe's (9, 4, 3), then the rest. Stopped after three seeds (session 15): 1 met (88.7 %),
    # 5 missed complex by 2.8 points, 6 was never promoted (docs/learning.md "Observation history")
    Variant("history-deep", "third recipe + deep victims + the UAV's frames of 1, 2 and 4 s ago",
            {**THIRD_RECIPE, "env.ranges.victim_distance_jitter": 5.5, "env.uav_history_steps": [0, 10, 20, 40]},
            (1, 5, 6, 9, 4, 3, 0, 2, 7, 8), baseline="third-recipe"),
    # history-deep with the UAV's curiosity of live-icm (session 16). Each half fixed what the other
    # missed: live-icm got stage 1 through on all five of its seeds (the recipe's never-promoted seed 9
    # included) and lost complex at the fork; history-deep lifted deep-victim's complex misses (seeds
    # 1 and 5: 42.6 % and 50.0 % to 88.7 % and 82.2 %) and lost seed 6 in stage 1's one-branch mode.
    # Seed order fixed before any seed ran: history-deep's misses (6, 5), the recipe's (9, 4, 3), the rest.
    # Stopped after four seeds (session 16): 6 and 9 met, 5 the UGV short, 4 never promoted
    Variant("history-deep-icm",
            "third recipe + deep victims + the UAV's frames of 1, 2 and 4 s ago + the UAV's curiosity made to work",
            {**THIRD_RECIPE, "env.ranges.victim_distance_jitter": 5.5, "env.uav_history_steps": [0, 10, 20, 40],
             **LIVE_UAV_ICM}, (6, 5, 9, 4, 3, 1, 0, 2, 7, 8), baseline="third-recipe"),
    # history-deep-icm's stage 1 without deep victims (a curriculum, session 16): the protocol's
    # victims until promotion, deep ones after it (env.stage2_ranges), with history and the UAV's
    # working curiosity all run long. history-deep-icm solved complex's fork on every seed it
    # promoted (the UAV at the victim in 98.8-100 % of complex episodes) and lost seed 4 in stage 1.
    # Of the runs with deep victims, the two stuck in stage 1 both had stacked frames (2 of 7, against
    # 0 of 8 with one frame), and live-icm alone got all five through. Seed order fixed before
    # any seed ran: the stage-1 misses (4 of history-deep-icm, 6 of history-deep, 9 of the recipe),
    # then history-deep-icm's UGV miss (5), then the rest. Stopped after three seeds (session 17):
    # 4 met, 6 missed complex (the UAV short), 9 hovered in stage 1 (docs/learning.md)
    Variant("curriculum-history-icm",
            "third recipe + the UAV's frames of 1, 2 and 4 s ago + its curiosity made to work + deep victims from stage 2",
            {**THIRD_RECIPE, "env.stage2_ranges": {"victim_distance_jitter": 5.5},
             "env.uav_history_steps": [0, 10, 20, 40], **LIVE_UAV_ICM}, (4, 6, 9, 5, 3, 1, 0, 2, 7, 8),
            baseline="third-recipe"),
    # deep victims with the UAV's working curiosity, one frame (session 17). Of the runs with one frame,
    # neither deep victims (0 of 8) nor live-icm (0 of 5) was ever stuck in stage 1; the three
    # candidates with stacked frames lost 3 of 10 there (curriculum-history-icm's seed 9 hovered).
    # This is the stage 1 of a history switched on at promotion, and deep victims' misses (1, 5, 6:
    # the UAV short at complex's fork) are what the working curiosity may fix. Seed order fixed
    # before any seed ran: deep-victim's misses (1, 5, 6), the recipe's (9, 4, 3), then 0, 2, 7, 8
    Variant("deep-live-icm", "third recipe + deep victims + the UAV's curiosity made to work",
            {**THIRD_RECIPE, "env.ranges.victim_distance_jitter": 5.5, **LIVE_UAV_ICM}, (1, 5, 6, 9, 4, 3, 0, 2, 7, 8),
            baseline="third-recipe"),
    # history-deep-icm with the history switched on at promotion (session 17): the UAV's past frames
    # are zeros in stage 1 and the weights that read them start at zero (env.uav_history_from_stage),
    # so stage 1 is a one-frame stage 1 (deep victims and live-icm: never stuck, 0 of 8 and 0 of 5),
    # and stage 2 is history-deep-icm's, which solved complex's fork on every seed it promoted. The
    # stacked runs lost 3 of 10 in stage 1. Seed order fixed before any seed ran: the stacked runs'
    # stage-1 misses (4, 9, 6), history-deep-icm's UGV miss (5), then 3, 1, 0, 2, 7, 8. Stopped after
    # six seeds (session 18): 4 met, 6 the UGV short, 1 the UAV short (docs/learning.md)
    Variant("late-history-deep-icm",
            "third recipe + deep victims + the UAV's curiosity made to work + its frames of 1, 2 and 4 s ago from stage 2",
            {**THIRD_RECIPE, **LATE_HISTORY_DEEP_ICM}, (4, 9, 6, 5, 3, 1, 0, 2, 7, 8), baseline="third-recipe"),
    # late-history-deep-icm with the UGV's curiosity made to work as well (session 17). Where
    # late-history-deep-icm missed, the UAV reached the victim in every complex episode and the UGV
    # collided (seed 6: 16.8 %); the UGV is the half whose curiosity is still dead. Seed order fixed
    # before any seed ran: late-history-deep-icm's UGV misses (6, 5), then 4, 9, 3, 1, 0, 2, 7, 8.
    # Stopped after three seeds (session 18): 5 met, 6 and 4 the UAV short (docs/learning.md)
    Variant("late-history-live-icm",
            "late-history-deep-icm + the UGV's curiosity made to work (ICM without prev_action, normalised, decaying)",
            {**THIRD_RECIPE, **LATE_HISTORY_DEEP_ICM, **LIVE_UGV_ICM}, (6, 5, 4, 9, 3, 1, 0, 2, 7, 8),
            baseline="third-recipe"),
    # for the firmware (issue 17): every episode a new vehicle (lidar noise and dropouts, mass, rate
    # lag, 0-2 steps of latency; minesar.sim.vehicle_noise: dr-full-v2's vehicle draws, without its
    # random mines) plus a dead time within the step up to ArduCopter's measured 64 ms (+ some) and
    # lags down to its 18 ms (deploy.rate_step, T/W 4); flown by experiments.ardupilot_gap once shipped
    Variant("vehicle-dr", "third recipe + vehicle randomised (lidar noise, mass, rate lag and dead time, latency)",
            {**THIRD_RECIPE, "env.randomize_vehicle": True,
             "env.vehicle_ranges": {"rate_delay_s": [0.0, 0.08], "rate_tau_s": [0.015, 0.10]}}, tuple(range(5)),
            baseline="third-recipe"),
    # vehicle-dr with the yaw axis lagging on its own, over what ArduCopter's yaw loop measured
    # (deploy.rate_step --axis yaw, T/W 4: 46 ms tuned, 382 ms with its defaults; roll and pitch 18 ms)
    Variant("vehicle-dr-yaw", "third recipe + vehicle randomised, the yaw axis with its own lag (46-450 ms)",
            {**THIRD_RECIPE, "env.randomize_vehicle": True,
             "env.vehicle_ranges": {"rate_delay_s": [0.0, 0.08], "rate_tau_s": [0.015, 0.10],
                                    "yaw_rate_tau_s": [0.04, 0.45]}}, tuple(range(5)), baseline="third-recipe"),
)

EVAL_LAYOUTS: tuple[str, ...] = ("original", "complex")
EVAL_EPISODES = 1000
GOAL = {"original": 0.95, "complex": 0.85}   # issue "Every seed learns": per seed
GOOD_EVAL = 0.95                            # a periodic evaluation on original at or above this is "solved"


def meets_goal(result: dict[str, Any]) -> bool:
    """A sweep result (one JSON of ``experiments.recipe_seeds``) at or above the goal on every layout."""
    f = result["final"]
    return all(f[layout]["success_rate"] >= goal for layout, goal in GOAL.items())


def recipe_of(variant: str) -> str:
    """The recipe a variant's runs changed, in the models table's words: the third one for the third
    recipe and every variant measured against it (``baseline``, followed to the end)."""
    v = by_name(variant)
    while v.name not in ("recipe", "third-recipe"):
        v = by_name(v.baseline)
    return "the third MineSAR recipe" if v.name == "third-recipe" else "the MineSAR recipe"


def run_id(variant: str, seed: int) -> str:
    return f"{variant}-s{seed}"


def by_name(name: str) -> Variant:
    for v in VARIANTS:
        if v.name == name:
            return v
    raise KeyError(f"no variant {name!r}; known: {[v.name for v in VARIANTS]}")


def apply_overrides(config: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """``config`` (a loaded YAML mapping) with dotted-key overrides set; parents are created."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in config.items()}
    for dotted, value in overrides.items():
        node = out
        *parents, leaf = dotted.split(".")
        for p in parents:
            node[p] = dict(node.get(p) or {})
            node = node[p]
        node[leaf] = value
    return out
