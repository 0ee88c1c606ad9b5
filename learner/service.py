"""The learner as a Zenoh service: actors on any machine attach to it.

Subscribes to ``minesar/<run>/traj/**``, validates every message (`minesar.wire`), drops
and counts bad ones per reason and per sender, feeds good segments to `LearnerCore`
through a bounded queue, publishes weights after each update and answers queries for
the latest weights (so an actor that starts late begins at once). Membership comes from
liveliness tokens ``minesar/<run>/alive/<actor>``. Membership is judged when a trajectory
*arrives*, not when the learner gets to it: a segment that arrived while its actor was alive is
trained on even if the actor has died since (it was in the ingest queue). Tokens and data travel
separately, so a segment from an actor without a token is held, not dropped at once: for up to
``unknown_actor_grace_s`` it waits for that actor's token (a restarted actor can publish before
its token is seen; a liveliness flap under load loses the token for a second or two), and a
segment arriving up to that long after the token went away is admitted too (in flight when its
actor died). Only what is still unclaimed after the grace is dropped as ``unknown_actor``.

Bounded under any input (issue 18): every queue or table a remote peer can fill has a bound in
`ServiceOptions` (bytes and ids held for actors without a token, ingest queue bytes, members,
status table, post-mortem files); a payload's size and frame header are checked on the Zenoh
thread before it is held or queued; beyond a bound the message is dropped and counted by
reason, and the drop log is rate-limited per reason (`minesar.wire.DropCounter`).

Listening defaults to loopback. Listening on other interfaces is explicit
(``--listen tcp/0.0.0.0:7447``); without ``--auth``/``--tls`` anyone who can reach the
port can then feed the learner data.
"""
from __future__ import annotations

import logging
import math
import os
import queue
import signal
from collections import OrderedDict, deque
import threading
import time
from dataclasses import dataclass
from typing import Any

from learner.config import TrainerConfig
from learner.core import LearnerCore
from learner.ingest import ByteBoundedQueue
from learner.progress import ProgressPrinter
from minesar.wire.policy_state import to_wire
from minesar.wire.security import zenoh_config
from minesar.wire import DropCounter, WireError, decode_segment, encode_weights, split_messages
from minesar.wire.counters import LineBudget
from minesar.wire.frame import check_header
from minesar.wire.messages import MAX_MESSAGE_BYTES
from minesar.wire.topics import alive_sub_key, parse_actor_key, parse_traj_key, traj_sub_key, weights_key, stats_sub_key

log = logging.getLogger("minesar.learner")
# What the learner asks its fleet to collect per policy version (the weights' ``pace``; the
# actors' flow control, actors/pacing.py, says why 1.5): in updates of its largest buffer
UPDATES_PER_VERSION = 1.5
# Fault injection for the soak (scripts/soak.sh), off unless this variable is "1": SIGUSR1 makes
# the learner publish one weights message whose tensors do not fit the network (as a learner
# holding such weights would); actors must drop it, count it and keep their policy.
FAULT_INJECTION_ENV = "MINESAR_FAULT_INJECTION"


def poisoned_weights(good: bytes) -> bytes:
    """``good`` (an encoded weights message) with one tensor's shape reversed (same bytes,
    well-formed msgpack) and a version far ahead, so every actor would try to adopt it."""
    from minesar.wire.frame import rewrite

    def poison(o: dict) -> None:
        a = o["agents"]["uav"]["net"]["trunk.body.0.weight"]
        a["shape"] = a["shape"][::-1]
        o["version"] = int(o["version"]) + 1000
    return rewrite(good, poison)  # a valid frame and CRC: the actors must refuse the content


@dataclass
class ServiceOptions:
    listen: str = "tcp/127.0.0.1:7447"
    run_id: str = "run"
    auth: str | None = None        # zenoh usrpwd dictionary file: one "user:password" per accepted actor
    tls: str | None = None         # YAML: root_ca, cert, key, mtls
    quiet: bool = False
    # segments waiting for the learner (BLOCK backpressure on the actors beyond). 0: one update's
    # worth of segments (both agents' buffers / horizon): a deeper queue only holds segments that
    # will be more than max_policy_lag versions old when the learner reaches them (measured in the
    # soak: docs/distributed.md).
    queue_size: int = 0
    extra_listen: tuple[str, ...] = ()
    device: str = "cpu"            # where the updates run (cpu, cuda, cuda:N)
    tensorboard: bool = True       # TensorBoard events beside metrics.jsonl when the package is there
    unknown_actor_grace_s: float = 10.0   # how long a segment without its actor's token is held
    unknown_actor_max_held: int = 64      # segments held per unknown actor (oldest dropped beyond)
    # Bounds on what a remote peer can make the learner keep (issue 18; docs/distributed.md,
    # "Bounds"). Each is far above what the run's own actors need, and caps what a hostile one gets.
    # All segments held for actors without a token: a restarted actor's few seconds of data before
    # its token is seen are ~20 KB segments, a few MB for a whole fleet; beyond, new ones are dropped
    # ("held_bytes"). Held segments admitted when their token comes count until the learner reads them.
    held_max_bytes: int = 32 * 2**20
    held_max_actors: int = 64             # distinct actor ids with held segments ("held_ids" beyond)
    # Bytes in the ingest queue: the count bound (one update of segments, ~128 x ~20 KB = 2.5 MB)
    # alone would let 16 MiB messages fill 2 GB. Beyond, the callback waits (BLOCK backpressure).
    ingest_max_bytes: int = 64 * 2**20
    max_actors: int = 1024                # liveliness tokens counted as members ("too_many_actors")
    status_max_actors: int = 1024         # actors in the status table ("status_ids" beyond)
    dropped_keep_max_bytes: int = 64 * 2**20  # post-mortem payloads kept in runs/<run>/dropped/
    # Zenoh sessions (actor processes, one each) the learner accepts: each can have messages in
    # reassembly (up to 17 MiB each, zenoh "rx/max_message_size"), so their number is a memory bound too
    max_sessions: int = 256


class LearnerService:
    def __init__(self, cfg: TrainerConfig, run_dir: str, opts: ServiceOptions, resume: bool = False) -> None:
        self.cfg, self.opts = cfg, opts
        self._obs_dims = cfg.env.obs_dims()   # a segment of another width is dropped as malformed
        self.zcfg = zenoh_config(listen=[opts.listen, *opts.extra_listen], auth_dictionary=opts.auth, tls=opts.tls)
        # zenoh's own bounds, before any of ours runs: no message reassembled beyond the largest
        # legal one we receive (a trajectory), and not more sessions than max_sessions
        self.zcfg.rx_max_message_bytes = MAX_MESSAGE_BYTES["traj"] + 2**20
        self.zcfg.max_sessions = opts.max_sessions
        # the env is the run's: every weights message carries it and actors build their envs from it
        self._env_wire = cfg.env.to_wire()
        self.core = LearnerCore(cfg, run_dir, resume=resume, meta={"listen": opts.listen, **cfg.env.flags()},
                                env=cfg.env.provenance(),
                                device=opts.device, tensorboard=opts.tensorboard)
        self.run_id = opts.run_id
        self.drops = DropCounter(log)
        self.q: ByteBoundedQueue = ByteBoundedQueue(opts.queue_size or self.auto_queue_size(cfg),
                                                    opts.ingest_max_bytes)
        self.alive: set[str] = set()
        self._left_at: OrderedDict[str, float] = OrderedDict()     # actor -> when its token went away (oldest first)
        self._held: dict[str, deque[tuple[float, str, bytes]]] = {}  # actor -> segments awaiting its token
        self._admitted: deque[tuple[str, bytes]] = deque()          # held segments whose token came
        self._held_bytes = 0                                        # bytes in _held and _admitted
        self._traj_max_bytes = MAX_MESSAGE_BYTES["traj"]
        self._kept_bytes = 0
        self._membership_log = LineBudget(per_window=60)  # joins/leaves: a token flood must not flood the log
        self.status: dict[str, dict[str, Any]] = {}
        self._lock = threading.Lock()
        self._latest: bytes = b""
        self._stop = threading.Event()
        self.progress = ProgressPrinter(quiet=opts.quiet)
        self.backpressure_waits = 0
        self.glued_recovered = 0   # payloads that were several whole messages (split, each validated)
        self.glued_segments = 0
        self._kept: dict[str, int] = {}
        self.weights_put_max_s = 0.0   # longest weights put since the last metrics line (BLOCK waits)

    @staticmethod
    def auto_queue_size(cfg: TrainerConfig) -> int:
        """One update's worth of segments: both agents' buffers over the shortest time horizon."""
        horizon = min(c.time_horizon for c in cfg.agents.values())
        return max(16, sum(c.buffer_size for c in cfg.agents.values()) // max(horizon, 1))

    @staticmethod
    def fleet_pace(cfg: TrainerConfig) -> int:
        """Samples the whole fleet collects per policy version: 1.5 updates of the largest buffer
        (6144 for the paper's 4096). Sent in every weights message, so actors follow this run's
        buffers; a fixed budget below one buffer made every update wait out the actors' patience."""
        return math.ceil(UPDATES_PER_VERSION * max(c.buffer_size for c in cfg.agents.values()))

    # ------------------------------------------------------------------ zenoh callbacks (other threads)
    def _on_traj(self, sample) -> None:
        """On a Zenoh thread: key, size and frame header are checked before anything is kept."""
        key = str(sample.key_expr)
        try:
            _, actor = parse_traj_key(key, self.run_id)
        except (WireError, ValueError) as e:
            self.drops.record(e if isinstance(e, WireError) else WireError("key", str(e)), sender=key[-64:])
            return
        payload = sample.payload
        n = len(payload)
        if n > self._traj_max_bytes:  # before to_bytes() copies it
            self.drops.drop("too_large", sender=actor, detail=f"traj: {n} bytes > {self._traj_max_bytes}")
            return
        data = payload.to_bytes()
        try:
            check_header(data, "traj", self._traj_max_bytes)
        except WireError as e:
            if e.reason != "trailing":  # several whole messages glued: _handle splits and checks them
                self.drops.record(e, sender=actor)
                self._keep_dropped(e.reason, actor, data)
                return
        now = time.monotonic()
        with self._lock:
            left = self._left_at.get(actor)
            if actor not in self.alive and (left is None or now - left > self.opts.unknown_actor_grace_s):
                self._hold(actor, key, data, now)
                return
        self._enqueue(key, data)

    def _enqueue(self, key: str, data: bytes) -> None:
        while not self._stop.is_set():
            try:
                self.q.put((key, data), timeout=0.5)
                return
            except queue.Full:
                self.backpressure_waits += 1  # the learner is behind: hold the actor (BLOCK congestion)

    def _hold(self, actor: str, key: str, data: bytes, now: float) -> None:
        """Keep a segment of an actor without a token until its token comes (caller holds the lock).
        Bounded per actor (oldest dropped), in distinct ids and in bytes overall (new ones dropped:
        O(1), and what is held already, likely a real actor's, is not pushed out by a flood)."""
        o = self.opts
        held = self._held.get(actor)
        if held is None:
            if len(self._held) >= o.held_max_actors:
                self.drops.drop("held_ids", sender=actor,
                                detail=f"no liveliness token; {o.held_max_actors} actors without one already held")
                return
            held = self._held[actor] = deque()
        if self._held_bytes + len(data) > o.held_max_bytes:
            if not held:
                del self._held[actor]
            self.drops.drop("held_bytes", sender=actor,
                            detail=f"no liveliness token; {self._held_bytes} bytes held, bound {o.held_max_bytes}")
            return
        held.append((now, key, data))
        self._held_bytes += len(data)
        if len(held) > o.unknown_actor_max_held:
            self._held_bytes -= len(held.popleft()[2])
            self.drops.drop("unknown_actor", sender=actor,
                            detail=f"no liveliness token; more than {o.unknown_actor_max_held} segments held")

    def _expire_held(self) -> None:
        """Drop what waited longer than the grace for a token that never came, and forget
        departures older than the grace."""
        now = time.monotonic()
        grace = self.opts.unknown_actor_grace_s
        expired: list[str] = []
        with self._lock:
            for actor, held in list(self._held.items()):
                while held and now - held[0][0] > grace:
                    self._held_bytes -= len(held.popleft()[2])
                    expired.append(actor)
                if not held:
                    del self._held[actor]
            while self._left_at and now - next(iter(self._left_at.values())) > grace:
                self._left_at.popitem(last=False)
        for actor in expired:
            self.drops.drop("unknown_actor", sender=actor,
                            detail=f"no liveliness token within {grace:g} s")

    def _on_alive(self, sample) -> None:
        import zenoh
        try:
            actor = parse_actor_key(str(sample.key_expr), self.run_id, kind="alive")
        except (WireError, ValueError):
            return
        with self._lock:
            if sample.kind == zenoh.SampleKind.DELETE:
                if actor not in self.alive:
                    return  # a token we did not count (beyond max_actors)
                self.alive.discard(actor)
                self._left_at.pop(actor, None)
                self._left_at[actor] = time.monotonic()  # newest last: _expire_held pops from the front
                while len(self._left_at) > self.opts.max_actors:
                    self._left_at.popitem(last=False)
                if self._membership_log.allow():
                    log.info("actor %s left", actor)
            else:
                if actor not in self.alive and len(self.alive) >= self.opts.max_actors:
                    self.drops.drop("too_many_actors", sender=actor,
                                    detail=f"liveliness token beyond the bound of {self.opts.max_actors} members")
                    return
                self.alive.add(actor)
                self._left_at.pop(actor, None)
                held = self._held.pop(actor, None)
                if held:  # its segments came before its token: admit them, oldest first
                    self._admitted.extend((key, data) for _, key, data in held)
                if self._membership_log.allow():
                    log.info("actor %s joined%s", actor, f" ({len(held)} held segments admitted)" if held else "")

    def _on_stats(self, sample) -> None:
        from minesar.wire import decode_status
        try:
            st = decode_status(sample.payload.to_bytes(), self.run_id)
        except WireError as e:
            self.drops.record(e, sender=str(sample.key_expr).rsplit("/", 1)[-1])
            return
        with self._lock:
            full = False
            if st.actor_id not in self.status and len(self.status) >= self.opts.status_max_actors:
                # full: a member's status pushes out one of an actor without a token, never the reverse
                victim = None
                if st.actor_id in self.alive:
                    victim = next((a for a in self.status if a not in self.alive), None)
                if victim is None:
                    full = True
                else:
                    del self.status[victim]
        if full:
            self.drops.drop("status_ids", sender=st.actor_id,
                            detail=f"status table at its bound of {self.opts.status_max_actors} actors")
            return
        with self._lock:
            self.status[st.actor_id] = {"env_steps": st.env_steps, "sps": st.sps, "policy_version": st.policy_version,
                                        "bad_weights": int(st.extra.get("bad_weights", 0)),
                                        # the env the actor steps (the learner's, sent with the weights)
                                        **{f"randomize_{r}": bool(st.extra.get(f"randomize_{r}", 0))
                                           for r in ("layout", "obstacles", "mine", "vehicle")},
                                        "pace_timeouts": int(st.extra.get("pace_timeouts", 0)),
                                        "samples_published": int(st.extra.get("samples_published", 0)),
                                        "pace_waits": int(st.extra.get("pace_waits", 0)),
                                        "pace_waited_s": float(st.extra.get("pace_waited_s", 0.0))}

    def _on_query(self, query) -> None:
        data = self._latest
        if data:
            from minesar.wire.session import reply_bytes  # DROP congestion control (its docstring says why)
            reply_bytes(query, weights_key(self.run_id), data)

    # ------------------------------------------------------------------ main loop
    def _publish_weights(self) -> None:
        agents = {a: to_wire(st) for a, st in self.core.policy_states().items()}
        self._latest = encode_weights(self.run_id, self.core.version, self.core.stage, agents, env=self._env_wire,
                                     pace=self.fleet_pace(self.cfg))
        t = time.monotonic()
        self.weights_pub.put(self._latest)
        self.weights_put_max_s = max(self.weights_put_max_s, time.monotonic() - t)  # a stalled subscriber shows here

    def _handle(self, key: str, data: bytes) -> None:
        try:
            agent, actor = parse_traj_key(key, self.run_id)
        except (WireError, ValueError) as e:
            self.drops.record(e if isinstance(e, WireError) else WireError("key", str(e)), sender=key[-64:])
            return
        try:  # membership was judged on arrival (_on_traj)
            segs = [decode_segment(data, self.run_id, actor_id=actor, agent=agent, obs_dims=self._obs_dims)[1]]
        except WireError as e:
            segs = self._glued(e, data, actor, agent)
            if segs is None:
                self.drops.record(e, sender=actor)
                self._keep_dropped(e.reason, actor, data)
                return
        for seg in segs:
            self.core.add_episodes(seg.episodes)
            self.core.add_segment(seg, actor_id=actor, nbytes=len(data) // len(segs))

    def _glued(self, err: WireError, data: bytes, actor: str, agent: str) -> list | None:
        """Segments of a payload that is several whole trajectory messages end to end (seen in the
        soak under SIGKILLs and load: msgpack ``ExtraData`` on our own actors' messages), each
        validated on its own; None when it is not that."""
        if err.reason != "trailing":
            return None
        parts = split_messages(data)
        if len(parts) < 2:
            return None
        try:
            segs = [decode_segment(p, self.run_id, actor_id=actor, agent=agent, obs_dims=self._obs_dims)[1]
                    for p in parts]
        except WireError:
            return None
        self.glued_recovered += 1
        self.glued_segments += len(segs)
        if self.glued_recovered == 1:
            log.warning("a trajectory payload from %s was %d whole messages end to end (%s bytes): each one "
                        "validated and kept; further ones are only counted (glued_payloads_recovered)",
                        actor, len(parts), "+".join(str(len(p)) for p in parts))
        self._keep_dropped("glued", actor, data)
        return segs

    def _keep_dropped(self, reason: str, sender: str, data: bytes, per_reason: int = 3) -> None:
        """The first few payloads of each drop reason, kept under the run folder for a post-mortem
        (at most ``dropped_keep_max_bytes`` in all). Called from Zenoh threads and the main loop."""
        with self._lock:
            n = self._kept.get(reason, 0)
            if n >= per_reason or self._kept_bytes + len(data) > self.opts.dropped_keep_max_bytes:
                return
            self._kept[reason] = n + 1
            self._kept_bytes += len(data)
        folder = self.core.run_dir / "dropped"
        try:
            folder.mkdir(exist_ok=True)
            (folder / f"{reason}-{n}-{sender[:64]}.bin").write_bytes(data)
        except OSError as e:  # diagnostics never stop training
            log.warning("could not keep a dropped payload: %s", e)

    def _on_signal(self, signum, frame) -> None:  # noqa: ARG002
        self._stop.set()

    def run(self, max_wall_s: float | None = None) -> None:
        from minesar.wire.session import declare_publisher, open_session
        old = (signal.signal(signal.SIGINT, self._on_signal), signal.signal(signal.SIGTERM, self._on_signal))
        poison = threading.Event()
        if os.environ.get(FAULT_INJECTION_ENV) == "1":  # scripts/soak.sh: SIGUSR1 = publish one poisoned message
            signal.signal(signal.SIGUSR1, lambda signum, frame: poison.set())
        session = open_session(self.zcfg)
        t0 = time.monotonic()
        try:
            # DROP where a subscriber's queue is full: one frozen subscriber held every weights put for
            # up to block_close_after_ms (60 s) and stopped training (tests/learner/test_hostile_peer.py); an
            # actor that missed a message gets the next one or queries (actors/actor.py)
            self.weights_pub = declare_publisher(session, weights_key(self.run_id), latest_only=True)
            self._publish_weights()
            subs = [
                session.declare_subscriber(traj_sub_key(self.run_id), self._on_traj),
                session.declare_subscriber(stats_sub_key(self.run_id), self._on_stats),
                session.liveliness().declare_subscriber(alive_sub_key(self.run_id), self._on_alive, history=True),
            ]
            qable = session.declare_queryable(weights_key(self.run_id), self._on_query)
            self.progress.note(f"learner {self.run_id} listening on {self.opts.listen} (stage {self.core.stage}, "
                               f"version {self.core.version}, env step {self.core.env_steps})")
            while not self._stop.is_set() and not self.core.done():
                if poison.is_set():
                    poison.clear()
                    self.weights_pub.put(poisoned_weights(self._latest))
                    log.warning("fault injection: published a weights message that does not fit the network")
                if max_wall_s is not None and time.monotonic() - t0 > max_wall_s:
                    break
                self._expire_held()
                self.drops.maybe_summary()
                quiet = self._membership_log.take_suppressed()
                if quiet:
                    log.warning("%d actor joins/leaves in the last minute not logged (token churn)", quiet)
                try:
                    with self._lock:
                        key, data = self._admitted.popleft()
                        self._held_bytes -= len(data)
                except IndexError:
                    try:
                        key, data = self.q.get(timeout=0.5)
                    except queue.Empty:
                        continue
                stage_seen = self.core.stage
                self._handle(key, data)
                self.core.after_ingest(stage_seen, self._publish_weights, self.progress, extra=self._extra_metrics,
                                       alive=self._alive_count)
        finally:
            self._stop.set()  # the subscriber callbacks stop queueing
            self.core.close()
            try:
                for s in locals().get("subs", []):
                    s.undeclare()
                if "qable" in locals():
                    qable.undeclare()
            except Exception:  # pragma: no cover - best effort on shutdown
                pass
            self._drain()
            self.core.save_checkpoint()
            session.close()
            signal.signal(signal.SIGINT, old[0])
            signal.signal(signal.SIGTERM, old[1])
            self.progress.close()

    def _drain(self) -> None:
        """Segments already received but still queued go into the buffers (and so into the
        final checkpoint, which saves them) instead of being lost with the process."""
        n = samples = 0
        before = dict(self.core.ingest)
        with self._lock:
            pending = list(self._admitted)
            self._admitted.clear()
            self._held_bytes -= sum(len(d) for _, d in pending)
        while True:
            if pending:
                key, data = pending.pop(0)
            else:
                try:
                    key, data = self.q.get_nowait()
                except queue.Empty:
                    break
            self._handle(key, data)
            n += 1
        if n:
            samples = self.core.ingest["samples"] - before["samples"]
            log.info("stopping: %d queued segments handled, %d samples buffered into the final checkpoint "
                     "(%d stale, %d of another stage dropped)", n, samples,
                     self.core.ingest["dropped_stale"] - before["dropped_stale"],
                     self.core.ingest["dropped_stage"] - before["dropped_stage"])

    def _alive_count(self) -> int:
        with self._lock:
            return len(self.alive)

    def _take_put_max(self) -> float:
        v, self.weights_put_max_s = self.weights_put_max_s, 0.0
        return v

    def _extra_metrics(self) -> dict[str, Any]:
        with self._lock:
            alive = sorted(self.alive)
            status = dict(self.status)
        return {"actors_alive": len(alive), "actors": alive, "dropped": self.drops.snapshot(),
                "dropped_invalid_total": self.drops.total, "ingest_queue": self.q.qsize(),
                "ingest_queue_bytes": self.q.nbytes, "held_bytes": self._held_bytes,
                "held_actors": len(self._held), "drop_log_lines": self.drops.logged_lines,
                "weights_put_max_s": round(self._take_put_max(), 3),
                "backpressure_waits": self.backpressure_waits, "actor_status": status,
                "glued_payloads_recovered": self.glued_recovered, "glued_segments_recovered": self.glued_segments,
                # weights messages the actors dropped (their own count, from their last status)
                "actor_bad_weights_total": sum(int(st.get("bad_weights", 0)) for st in status.values())}
