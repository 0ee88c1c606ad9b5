"""Who the learner trains on: membership judged on arrival, with a grace for tokens and data
that travel separately (the soak lost 287 segments of restarted and dying actors to this).

Drives LearnerService's Zenoh callbacks with stand-in samples, so no session is needed."""
from __future__ import annotations

import dataclasses
import time
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import zenoh

from learner.config import default_config
from learner.service import LearnerService, ServiceOptions
from minesar.nn.policy import Policy
from minesar.segment import Segment
from minesar.sim.spec import OBS_DIM
from minesar.wire import encode_segment
from minesar.wire.topics import alive_key, traj_key

torch.set_num_threads(1)
RUN, T = "m", 16


class _Bytes:
    def __init__(self, b: bytes) -> None:
        self.b = b

    def to_bytes(self) -> bytes:
        return self.b

    def __len__(self) -> int:  # as zenoh.ZBytes: the learner checks the size before copying
        return len(self.b)


def sample(key: str, data: bytes = b"", kind=zenoh.SampleKind.PUT):
    return SimpleNamespace(key_expr=key, payload=_Bytes(data), kind=kind)


def service(tmp_path, grace: float = 10.0, max_held: int = 64) -> LearnerService:
    base = default_config()
    agents = {a: dataclasses.replace(c, buffer_size=10_000, batch_size=16, num_epoch=1, hidden_units=8)
              for a, c in base.agents.items()}
    cfg = dataclasses.replace(base, agents=agents)
    opts = ServiceOptions(run_id=RUN, quiet=True, tensorboard=False, unknown_actor_grace_s=grace,
                          unknown_actor_max_held=max_held)
    return LearnerService(cfg, str(tmp_path / "run"), opts)


def segment_bytes(svc: LearnerService, actor: str) -> bytes:
    pol = Policy.from_state(svc.core.trainers["uav"].policy_state(1))
    obs = np.random.default_rng(0).normal(size=(T, OBS_DIM["uav"])).astype(np.float32)
    a, logp = pol.act_with_logp(obs)
    seg = Segment("uav", obs, a, logp, np.zeros(T, np.float32), np.zeros(T, bool), np.zeros(T, bool),
                  obs.copy(), policy_version=0, stage=1)
    return encode_segment(RUN, actor, seg)


def pump(svc: LearnerService) -> None:
    """What the main loop does with what has arrived (without waiting on the queue)."""
    svc._expire_held()
    while svc._admitted:
        svc._handle(*svc._admitted.popleft())
    while not svc.q.empty():
        svc._handle(*svc.q.get_nowait())


def join(svc, actor):
    svc._on_alive(sample(alive_key(RUN, actor)))


def leave(svc, actor):
    svc._on_alive(sample(alive_key(RUN, actor), kind=zenoh.SampleKind.DELETE))


def traj(svc, actor, data):
    svc._on_traj(sample(traj_key(RUN, "uav", actor), data))


def test_segment_queued_while_alive_counts_after_its_actor_died(tmp_path):
    svc = service(tmp_path)
    data = segment_bytes(svc, "a-0")
    join(svc, "a-0")
    traj(svc, "a-0", data)      # arrives while alive, waits in the ingest queue
    leave(svc, "a-0")           # the actor is killed before the learner gets to it
    pump(svc)
    assert svc.core.per_actor["a-0"] == T
    assert svc.drops.total == 0


def test_segment_before_its_token_is_held_then_admitted(tmp_path):
    svc = service(tmp_path)
    data = segment_bytes(svc, "a-1")
    traj(svc, "a-1", data)
    traj(svc, "a-1", data)
    pump(svc)
    assert svc.core.per_actor["a-1"] == 0 and svc.drops.total == 0  # held, not yet trained on, not dropped
    join(svc, "a-1")
    pump(svc)
    assert svc.core.per_actor["a-1"] == 2 * T
    assert svc.drops.total == 0


def test_segment_in_flight_when_its_actor_left_is_admitted_within_the_grace(tmp_path):
    svc = service(tmp_path)
    data = segment_bytes(svc, "a-2")
    join(svc, "a-2")
    leave(svc, "a-2")
    traj(svc, "a-2", data)      # data overtaken by the token's removal
    pump(svc)
    assert svc.core.per_actor["a-2"] == T and svc.drops.total == 0


def test_stranger_is_dropped_after_the_grace_and_never_trained_on(tmp_path):
    svc = service(tmp_path, grace=0.2)
    data = segment_bytes(svc, "stranger")
    traj(svc, "stranger", data)
    pump(svc)
    assert svc.drops.total == 0
    time.sleep(0.3)
    pump(svc)
    snap = svc.drops.snapshot()
    assert snap["by_reason"] == {"unknown_actor": 1}
    assert snap["by_sender"] == {"stranger": {"unknown_actor": 1}}
    join(svc, "stranger")       # a token that comes after the grace admits nothing dropped
    pump(svc)
    assert svc.core.per_actor["stranger"] == 0


def test_departed_actor_is_unknown_again_after_the_grace(tmp_path):
    svc = service(tmp_path, grace=0.2)
    data = segment_bytes(svc, "a-3")
    join(svc, "a-3")
    leave(svc, "a-3")
    time.sleep(0.3)
    traj(svc, "a-3", data)
    time.sleep(0.3)
    pump(svc)
    assert svc.core.per_actor["a-3"] == 0
    assert svc.drops.snapshot()["by_reason"] == {"unknown_actor": 1}


def test_held_segments_are_bounded_per_actor(tmp_path):
    svc = service(tmp_path, max_held=3)
    data = segment_bytes(svc, "flood")
    for _ in range(5):
        traj(svc, "flood", data)
    assert len(svc._held["flood"]) == 3
    assert svc.drops.snapshot()["by_reason"] == {"unknown_actor": 2}
    join(svc, "flood")
    pump(svc)
    assert svc.core.per_actor["flood"] == 3 * T


def test_stage2_does_not_keep_uav_returns_forever(tmp_path):
    from minesar.segment import EpisodeStat
    svc = service(tmp_path)
    core = svc.core
    core.stage_ctl._stage = 2  # as after a promotion
    assert core.stage == 2
    for _ in range(100):
        core.add_episodes([EpisodeStat("uav", 1.0, T, True, False, False, False)])
    assert core._pending_uav_returns == []


def test_payload_of_two_whole_messages_is_split_and_each_validated(tmp_path):
    svc = service(tmp_path)
    one = segment_bytes(svc, "g-0")
    join(svc, "g-0")
    traj(svc, "g-0", one + one)
    pump(svc)
    assert svc.core.per_actor["g-0"] == 2 * T
    assert svc.drops.total == 0 and svc.glued_recovered == 1 and svc.glued_segments == 2
    assert (tmp_path / "run" / "dropped" / "glued-0-g-0.bin").read_bytes() == one + one


def test_glued_payload_with_a_bad_part_is_dropped_whole(tmp_path):
    import msgpack
    svc = service(tmp_path)
    one = segment_bytes(svc, "g-1")
    other_actor = segment_bytes(svc, "g-2")    # valid, but another actor's message on g-1's key
    join(svc, "g-1")
    traj(svc, "g-1", one + other_actor)
    traj(svc, "g-1", one + msgpack.packb({"v": 1}))    # a whole message and bytes that are not one
    traj(svc, "g-1", one + one[:100])          # a whole message and a cut one: not two messages
    pump(svc)
    assert svc.core.per_actor["g-1"] == 0 and svc.glued_recovered == 0
    assert svc.drops.snapshot()["by_reason"] == {"trailing": 3}
    kept = sorted(x.name for x in (tmp_path / "run" / "dropped").iterdir())
    assert kept == ["trailing-0-g-1.bin", "trailing-1-g-1.bin", "trailing-2-g-1.bin"]


def test_ingest_queue_holds_one_update_of_segments(tmp_path):
    """A deeper queue only holds segments that will be stale when the learner reaches them."""
    base = default_config()
    assert LearnerService.auto_queue_size(base) == (4096 + 4096) // 64
    svc = service(tmp_path)      # buffer_size 10,000 per agent, horizon 64
    assert svc.q.maxsize == 20_000 // 64


# ---------------------------------------------------------------- bounds (issue 18)
def bounded_service(tmp_path, **bounds) -> LearnerService:
    svc = service(tmp_path)
    svc.opts = dataclasses.replace(svc.opts, **bounds)
    return svc


def test_held_bytes_are_bounded_overall_and_new_ones_dropped(tmp_path):
    data = segment_bytes(service(tmp_path / "a"), "x0")
    svc = bounded_service(tmp_path, held_max_bytes=3 * len(data) + 10)
    for i in range(6):
        traj(svc, f"x{i}", segment_bytes(svc, f"x{i}"))
    assert svc._held_bytes <= svc.opts.held_max_bytes and sorted(svc._held) == ["x0", "x1", "x2"]
    assert svc.drops.snapshot()["by_reason"] == {"held_bytes": 3}
    join(svc, "x1")                      # admitted: still counted until the learner reads them
    assert svc._held_bytes == 3 * len(data)
    while svc._admitted:                 # what the main loop does with them
        key, d = svc._admitted.popleft()
        svc._held_bytes -= len(d)
        svc._handle(key, d)
    assert svc._held_bytes == 2 * len(data) and svc.core.per_actor["x1"] == T


def test_held_ids_are_bounded(tmp_path):
    svc = bounded_service(tmp_path, held_max_actors=2)
    for i in range(5):
        traj(svc, f"y{i}", segment_bytes(svc, f"y{i}"))
    assert sorted(svc._held) == ["y0", "y1"]
    assert svc.drops.snapshot()["by_reason"] == {"held_ids": 3}


def test_a_bad_frame_is_dropped_before_it_is_held(tmp_path):
    svc = service(tmp_path)
    good = segment_bytes(svc, "z0")
    traj(svc, "z0", b"\x00" * 24 + good[24:])   # the soak's damage
    traj(svc, "z0", good[16:])                  # a schema-1 message
    big = b"MSAR" + bytes(16 * 2**20)           # beyond the size cap
    traj(svc, "z0", big)
    assert not svc._held and svc._held_bytes == 0
    assert svc.drops.snapshot()["by_reason"] == {"header": 1, "schema_version": 1, "too_large": 1}


def test_members_and_status_table_are_bounded_and_departures_forgotten(tmp_path):
    from minesar.wire import encode_status
    from minesar.wire.topics import stats_key
    svc = bounded_service(tmp_path, max_actors=3, status_max_actors=2, unknown_actor_grace_s=0.1)
    for i in range(5):
        join(svc, f"m{i}")
    assert svc.alive == {"m0", "m1", "m2"}
    leave(svc, "m4")                            # a token never counted: nothing to forget
    for i in range(3):
        leave(svc, f"m{i}")
    assert len(svc._left_at) == 3
    time.sleep(0.2)
    svc._expire_held()
    assert not svc._left_at
    for i in range(4):
        st = encode_status(RUN, f"m{i}", env_steps=1, episodes=0, sps=1.0, policy_version=0)
        svc._on_stats(sample(stats_key(RUN, f"m{i}"), st))
    assert sorted(svc.status) == ["m0", "m1"]
    assert svc.drops.snapshot()["by_reason"] == {"too_many_actors": 2, "status_ids": 2}


def test_ingest_queue_is_bounded_in_bytes(tmp_path):
    import queue as _queue
    from learner.ingest import ByteBoundedQueue
    q = ByteBoundedQueue(maxsize=100, max_bytes=1000)
    q.put(("k", b"x" * 2000))                   # one item always fits an empty queue
    with pytest.raises(_queue.Full):
        q.put(("k", b"x"), timeout=0.01)
    assert q.get_nowait() == ("k", b"x" * 2000) and q.nbytes == 0
    for _ in range(4):
        q.put(("k", b"x" * 250), block=False)
    with pytest.raises(_queue.Full):
        q.put(("k", b"x"), block=False)
    assert q.nbytes == 1000 and q.qsize() == 4


def test_a_members_status_pushes_out_a_strangers_when_the_table_is_full(tmp_path):
    from minesar.wire import encode_status
    from minesar.wire.topics import stats_key
    svc = bounded_service(tmp_path, status_max_actors=2)

    def status(actor):
        svc._on_stats(sample(stats_key(RUN, actor), encode_status(RUN, actor, env_steps=1, episodes=0, sps=1.0,
                                                                  policy_version=0)))
    status("s0")
    status("s1")
    status("s2")                       # a stranger, table full: dropped
    join(svc, "m0")
    status("m0")                       # a member: replaces a stranger
    assert sorted(svc.status) == ["m0", "s1"] or sorted(svc.status) == ["m0", "s0"]
    assert svc.drops.snapshot()["by_reason"] == {"status_ids": 1}
