"""Flow control for actors: the fleet collects about 1.5 updates' worth per policy version.

An update's worth is counted in samples of the agent the learner is short of (``stage_progress``).

Why: Zenoh's BLOCK congestion control only holds an actor once every buffer between it and
the learner is full, and on one machine those buffers (the publisher's queue, the loopback
socket, the subscriber's) hold tens of megabytes: hundreds of segments, many updates' worth.
What the learner reads from there is older than ``max_policy_lag`` and is dropped as stale
(most of it, in the soak without pacing). An actor that stops stepping after ``budget`` env
steps on one policy version, until the learner's next weights come, keeps what is in flight
near what the learner will use. ``patience_s`` bounds the wait, so a lost weights message or
a learner that needs more than this actor's budget cannot stall the fleet.

The budget is the fleet's: each actor takes its share (`fleet_share`) of
``--fleet-steps-per-version`` over ``--fleet-actors`` (default: the actors its launcher starts;
give the run's total when actors on several machines feed one learner). Counting the actors
alive from their liveliness tokens does not work: peers see only the learner's, not each
other's (tried: every actor counted itself alone). When actors outpace the learner, a fleet
budget of k updates per version has up to 1 - 1/k of what it sends dropped as stale; k = 1
would serialise collection and updates and starve the learner whenever some of a version's
data is lost (a killed actor). The learner asks for k = 1.5 of its largest buffer in every
weights message (``pace``; 6144 with the paper's 4096), so the budget follows the run's config: at most a third stale, and a third of a version's data can be lost before the
learner waits for the actors' patience. The soaks that measured each of these (stale shares
with and without pacing, per budget) are in docs/distributed.md (its messages section on
BLOCK and pacing, and "Soak").
"""
from __future__ import annotations

import time
from typing import Callable, Hashable, Mapping

from minesar.sim.spec import stage_agents


# 1.5 updates of the paper's buffer (4096 samples per agent) for the whole fleet: the budget
# until a learner's weights say otherwise (one that sends no pace)
FLEET_STEPS_PER_VERSION = 6144


def fleet_share(total: int, actors: int, granularity: int) -> int:
    """This actor's budget when ``total`` env steps per version are shared by ``actors``:
    never below one collect (``granularity``), which an actor cannot split; 0 stays 0."""
    if total <= 0:
        return 0
    return max(int(granularity), -(-int(total) // max(1, int(actors))))


def stage_progress(samples: Mapping[str, int], stage: int) -> int:
    """What a version's budget counts: the samples sent of the agent the learner waits for, the
    slowest of those it trains (``learner.core``: ready when every training agent has a buffer).
    Counting env steps instead stalled stage 2: an arrived UAV sends no samples while the UGV
    drives on, so early in stage 2 one budget of env steps held a few hundred UAV samples, the
    learner could not update, and every version cost the actor its whole patience (30 s)."""
    return min(int(samples.get(a, 0)) for a in stage_agents(stage))


class VersionPacer:
    """Decides, before each collect, whether the actor should wait for newer weights."""

    def __init__(self, budget: int, patience_s: float = 30.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if budget < 0:
            raise ValueError(f"budget: env steps per policy version must be >= 0 (0: no limit), got {budget}")
        if patience_s <= 0:
            raise ValueError(f"patience_s: must be > 0, got {patience_s}")
        self.budget, self.patience_s, self.clock = int(budget), float(patience_s), clock
        self.version: Hashable | None = None
        self.start_steps = 0
        self.waiting_since: float | None = None
        self.waits = 0        # times the budget was spent before new weights came
        self.timeouts = 0     # waits that ran out of patience (the actor went on)
        self.waited_s = 0.0   # time spent waiting, all waits together

    def should_wait(self, version: Hashable, env_steps: int) -> bool:
        """True while the budget of ``version`` is spent and patience lasts; call again soon.
        ``version`` is whatever identifies the weights in use: the actor passes (policy
        version, stage), since Algorithm 1's switch republishes the same version for stage 2."""
        if version != self.version:
            self._end_wait()
            self.version, self.start_steps = version, env_steps
            return False
        if self.budget == 0 or env_steps - self.start_steps < self.budget:
            return False
        now = self.clock()
        if self.waiting_since is None:
            self.waiting_since = now
            self.waits += 1
        if now - self.waiting_since < self.patience_s:
            return True
        self._end_wait()
        self.timeouts += 1
        self.start_steps = env_steps  # a new budget on the same version
        return False

    def _end_wait(self) -> None:
        if self.waiting_since is not None:
            self.waited_s += self.clock() - self.waiting_since
            self.waiting_since = None
