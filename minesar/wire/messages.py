"""msgpack message schemas of the distributed system, with strict validation.

Every message is a msgpack map ``{"v": SCHEMA_VERSION, "kind": ..., ...}``; numpy
arrays travel as `minesar.wire.arrays` maps. Kinds:

- ``traj``    one `Segment` of one agent from one actor
  (run_id, actor_id, agent, policy_version, stage, arrays{obs, actions, logp, rewards,
  terminated, truncated, next_obs}, episodes[{agent, ret, length, arrived, collided,
  timeout, success}])
- ``weights`` the learner's policy (run_id, version, stage, agents{agent: {net{name: array},
  net_kwargs{obs_dim, action_kind, action_dim, hidden, layers[, norm_clip][, mirror]}, obs_norm{mean, var, count}}},
  env: the run's env as `EnvConfig.to_wire` gives it, or nil; pace: the samples the whole fleet
  collects per policy version, the learner's ask from its buffer sizes, or nil);
  the net must be exactly the declared network (`net_layout`: every tensor's name, shape and
  dtype float32, from net_kwargs and the agent's spaces), so a message that passes the wire
  check always loads into a policy
- ``status``  an actor's progress (run_id, actor_id, env_steps, episodes, sps,
  policy_version, time, extra{name: number})

On the wire each map travels inside a 16-byte frame (`minesar.wire.frame`: magic, version,
kind, length, CRC32C over the whole message), so damage that leaves valid msgpack is still
refused (reason ``checksum``).

Each ``decode_*`` takes the raw bytes (a Zenoh payload is ``ZBytes``: call
``.to_bytes()`` first), checks size, the frame and its CRC, msgpack limits, schema version, kind, exact key
sets, types, dtypes, shapes against the agent's spaces, finiteness and ranges, and
raises only `WireError` (``err.reason`` is a stable key for drop counters).
Encoders run the same checks, so a sender learns of a bad message before sending.
"""
from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from typing import Any, Mapping

import msgpack
import numpy as np

from minesar.segment import SEGMENT_ARRAYS, EpisodeStat, Segment, check_arrays
from minesar.sim.history import allowed_obs_dims
from minesar.sim.spec import ACTION_SPECS, AGENTS, OBS_DIM
from minesar.wire.arrays import decode_array, encode_array, is_finite
from minesar.wire.errors import WireError
from minesar.wire.frame import VERSION as _FRAME_VERSION
from minesar.wire.frame import open_frame, seal, split_frames
from minesar.wire.topics import validate_actor_id, validate_agent, validate_run_id

# 2: the frame with its CRC32C (minesar.wire.frame); 1 was the bare msgpack map
SCHEMA_VERSION = _FRAME_VERSION
KINDS: tuple[str, ...] = ("traj", "weights", "status")
MiB = 1024 * 1024
# Size caps per kind (bytes of the whole encoded message). Mutate to reconfigure
# process-wide, or pass ``max_bytes=`` per call.
MAX_MESSAGE_BYTES: dict[str, int] = {"traj": 16 * MiB, "weights": 64 * MiB, "status": 64 * 1024}
MAX_T = 32768              # segment length cap (steps), also ``max_t=`` per call
MAX_NET_TENSORS = 4096     # entries of one agent's "net" map
MAX_NAME_LEN = 256         # tensor / extra names
MAX_STR_LEN = 4096         # any msgpack string
MAX_KWARGS_DEPTH = 8
MAX_EXTRA = 64             # entries of status "extra"
STAGES: tuple[int, ...] = (1, 2)
_INT_MAX = 2**63 - 1

TRAJ_ARRAYS: tuple[str, ...] = SEGMENT_ARRAYS
_EPISODE_KEYS: tuple[str, ...] = ("agent", "ret", "length", "arrived", "collided", "timeout", "success")
_KEYS = {
    "traj": frozenset(("v", "kind", "run_id", "actor_id", "agent", "policy_version", "stage", "arrays", "episodes")),
    "weights": frozenset(("v", "kind", "run_id", "version", "stage", "agents", "env", "pace")),
    "status": frozenset(("v", "kind", "run_id", "actor_id", "env_steps", "episodes", "sps",
                         "policy_version", "time", "extra")),
}
_AGENT_W_KEYS = frozenset(("net", "net_kwargs", "obs_norm"))
# The declared architecture (minesar.nn.networks.ActorCritic.net_kwargs + the normaliser's clip).
_NET_KWARGS = frozenset(("obs_dim", "action_kind", "action_dim", "hidden", "layers"))
_NET_KWARGS_OPTIONAL = frozenset(("norm_clip", "mirror"))
MAX_HIDDEN = 8192
MAX_LAYERS = 16
NET_DTYPE = np.float32
_OBS_NORM_KEYS = frozenset(("mean", "var", "count"))


# --------------------------------------------------------------------------- data
@dataclass
class ObsNorm:
    """Running observation normaliser state of one agent."""

    mean: np.ndarray   # [obs_dim] float32/float64
    var: np.ndarray    # [obs_dim] float32/float64, >= 0
    count: float


@dataclass
class AgentWeights:
    net: dict[str, np.ndarray]       # state_dict as numpy (caller converts tensors)
    net_kwargs: dict[str, Any]       # constructor kwargs (json-able; tuples come back as lists)
    obs_norm: ObsNorm


@dataclass
class WeightsMessage:
    run_id: str
    version: int
    stage: int
    agents: dict[str, AgentWeights]
    # the run's env (minesar.sim.env_config.EnvConfig.to_wire): actors build their envs from it.
    # Checked here as plain data only; the actor validates it as an EnvConfig.
    env: dict[str, Any] | None = None
    # samples of the agent the learner is short of that the whole fleet collects per policy
    # version (actors.pacing): the learner sizes it from its own buffers, so a config with larger
    # buffers does not leave the actors waiting out their patience for every update. nil: the
    # actors' own default.
    pace: int | None = None


@dataclass
class StatusMessage:
    run_id: str
    actor_id: str
    env_steps: int
    episodes: int
    sps: float
    policy_version: int
    time: float
    extra: dict[str, float | int] = field(default_factory=dict)


# --------------------------------------------------------------------------- helpers
def _max_bytes(kind: str, max_bytes: int | None) -> int:
    return MAX_MESSAGE_BYTES[kind] if max_bytes is None else int(max_bytes)


def _no_ext(code: int, data: bytes) -> Any:
    raise ValueError("msgpack ext types are not allowed")


def _unpack(data: Any, kind: str, max_bytes: int | None, max_t: int) -> dict:
    limit = _max_bytes(kind, max_bytes)
    body = open_frame(data, kind, limit)  # type, size, header, CRC32C: before msgpack reads a byte
    try:
        obj = msgpack.unpackb(
            body, raw=False, strict_map_key=True, use_list=True,
            max_str_len=MAX_STR_LEN, max_bin_len=limit, max_ext_len=0, ext_hook=_no_ext,
            max_array_len=max(max_t, 1024), max_map_len=max(MAX_NET_TENSORS, len(AGENTS)) + 16,
        )
    except WireError:
        raise
    except Exception as e:  # ValueError, ExtraData, FormatError, StackError, UnicodeDecodeError, ...
        raise WireError("msgpack", f"{kind}: {type(e).__name__}: {str(e)[:120]}") from None
    if not isinstance(obj, dict):
        raise WireError("type", f"{kind}: top level is {type(obj).__name__}, want map")
    v = obj.get("v")
    if type(v) is not int or v != SCHEMA_VERSION:
        raise WireError("schema_version", f"{kind}: schema version {str(v)[:20]}, want {SCHEMA_VERSION}")
    k = obj.get("kind")
    if k != kind:
        raise WireError("kind", f"kind {str(k)[:20]!r}, want {kind!r}")
    _check_keys(obj, _KEYS[kind], kind)
    return obj


def _check_keys(d: Any, want: frozenset, what: str) -> None:
    if not isinstance(d, dict):
        raise WireError("type", f"{what}: expected map, got {type(d).__name__}")
    keys = set(d.keys())
    missing = want - keys
    if missing:
        raise WireError("missing_key", f"{what}: missing {sorted(missing)}")
    extra = keys - want
    if extra:
        raise WireError("unknown_key", f"{what}: unknown {sorted(repr(x)[:40] for x in extra)[:5]}")


def _int(v: Any, what: str, lo: int = 0, hi: int = _INT_MAX) -> int:
    if type(v) is not int and not isinstance(v, np.integer):
        raise WireError("type", f"{what}: {type(v).__name__}, want int")
    v = int(v)
    if not lo <= v <= hi:
        raise WireError("value", f"{what}: {v} outside {lo}..{hi}")
    return v


def _float(v: Any, what: str, lo: float | None = None) -> float:
    if type(v) not in (int, float) and not isinstance(v, (np.floating, np.integer)):
        raise WireError("type", f"{what}: {type(v).__name__}, want number")
    f = float(v)
    if not math.isfinite(f):
        raise WireError("nonfinite", f"{what}: {f}")
    if lo is not None and f < lo:
        raise WireError("value", f"{what}: {f} < {lo}")
    return f


def _bool(v: Any, what: str) -> bool:
    if type(v) is not bool and not isinstance(v, np.bool_):
        raise WireError("type", f"{what}: {type(v).__name__}, want bool")
    return bool(v)


def _name(v: Any, what: str) -> str:
    if not isinstance(v, str):
        raise WireError("type", f"{what}: name is {type(v).__name__}, want str")
    if not 0 < len(v) <= MAX_NAME_LEN:
        raise WireError("value", f"{what}: name length {len(v)} outside 1..{MAX_NAME_LEN}")
    return v


def _run_id(v: Any, expect: str | None) -> str:
    rid = validate_run_id(v)
    if expect is not None and rid != expect:
        raise WireError("run_id", f"message for run {rid!r}, this is {expect!r}")
    return rid


def _actor_id(v: Any, expect: str | None) -> str:
    aid = validate_actor_id(v)
    if expect is not None and aid != expect:
        raise WireError("actor_id", f"message from {aid!r} on the key of {expect!r}")
    return aid


def _stage(v: Any) -> int:
    s = _int(v, "stage", 0, _INT_MAX)
    if s not in STAGES:
        raise WireError("value", f"stage {s} not in {STAGES}")
    return s


def _pack(obj: dict, kind: str, max_bytes: int | None) -> bytes:
    out = seal(kind, msgpack.packb(obj, use_bin_type=True))
    limit = _max_bytes(kind, max_bytes)
    if len(out) > limit:
        raise WireError("too_large", f"{kind}: encoded {len(out)} bytes > {limit}")
    return out


# --------------------------------------------------------------------------- traj
def _check_segment_arrays(agent: str, arrs: Mapping[str, Any], max_t: int, obs_dim: int | None = None) -> int:
    """Check the seven arrays of a segment against the agent's spaces (``obs_dim``: the run's
    observation width, default one frame); return T."""
    for name in TRAJ_ARRAYS:
        if not isinstance(arrs[name], np.ndarray):
            raise WireError("type", f"traj[{agent}].{name}: not an array")
    d = OBS_DIM[agent] if obs_dim is None else int(obs_dim)
    obs = arrs["obs"]
    if obs.ndim != 2 or obs.shape[1] != d:
        raise WireError("shape", f"traj[{agent}].obs: shape {obs.shape}, want (T, {d})")
    t = int(obs.shape[0])
    if not 1 <= t <= max_t:
        raise WireError("length", f"traj[{agent}]: T={t} outside 1..{max_t}")
    problem = check_arrays(agent, dict(arrs), t, d)
    if problem is not None:
        reason, name, detail = problem
        raise WireError(reason, f"traj[{agent}].{name}: {detail}")
    return t


def _episode_from(d: Any, i: int) -> EpisodeStat:
    what = f"traj.episodes[{i}]"
    _check_keys(d, frozenset(_EPISODE_KEYS), what)
    return EpisodeStat(
        agent=validate_agent(d["agent"]),
        ret=_float(d["ret"], what + ".ret"),
        length=_int(d["length"], what + ".length"),
        arrived=_bool(d["arrived"], what + ".arrived"),
        collided=_bool(d["collided"], what + ".collided"),
        timeout=_bool(d["timeout"], what + ".timeout"),
        success=_bool(d["success"], what + ".success"),
    )


def encode_segment(run_id: str, actor_id: str, seg: Segment, *,
                   max_bytes: int | None = None, max_t: int = MAX_T, obs_dim: int | None = None) -> bytes:
    """Encode one segment; raises `WireError` if it breaks the contract or the size cap
    (``obs_dim``: the run's observation width, default one frame)."""
    validate_run_id(run_id)
    validate_actor_id(actor_id)
    agent = validate_agent(seg.agent)
    arrs = {n: getattr(seg, n) for n in TRAJ_ARRAYS}
    t = _check_segment_arrays(agent, arrs, max_t, obs_dim)
    if len(seg.episodes) > t:
        raise WireError("too_large", f"traj: {len(seg.episodes)} episodes in {t} steps")
    eps = []
    for i, e in enumerate(seg.episodes):
        ep = {"agent": e.agent, "ret": e.ret, "length": e.length, "arrived": e.arrived,
              "collided": e.collided, "timeout": e.timeout, "success": e.success}
        eps.append(_episode_dict(_episode_from(ep, i)))  # validate + normalise types
    obj = {
        "v": SCHEMA_VERSION, "kind": "traj", "run_id": run_id, "actor_id": actor_id, "agent": agent,
        "policy_version": _int(seg.policy_version, "policy_version"), "stage": _stage(seg.stage),
        "arrays": {n: encode_array(a) for n, a in arrs.items()}, "episodes": eps,
    }
    return _pack(obj, "traj", max_bytes)


def _episode_dict(e: EpisodeStat) -> dict:
    return {"agent": e.agent, "ret": float(e.ret), "length": int(e.length), "arrived": bool(e.arrived),
            "collided": bool(e.collided), "timeout": bool(e.timeout), "success": bool(e.success)}


def decode_segment(data: bytes, run_id: str | None = None, *, actor_id: str | None = None,
                   agent: str | None = None, max_bytes: int | None = None,
                   max_t: int = MAX_T, obs_dims: Mapping[str, int] | None = None) -> tuple[str, Segment]:
    """Decode and validate a ``traj`` message; return ``(actor_id, segment)``.

    ``run_id`` / ``actor_id`` / ``agent``, when given (e.g. parsed from the Zenoh
    key), must match the message ("run_id", "actor_id", "unknown_agent"). ``obs_dims``: the
    run's observation width per agent (frames stacked); default one frame each. A segment of
    another width is refused ("shape"), so a peer cannot make the learner hold wider arrays.
    """
    obj = _unpack(data, "traj", max_bytes, max_t)
    _run_id(obj["run_id"], run_id)
    aid = _actor_id(obj["actor_id"], actor_id)
    ag = validate_agent(obj["agent"])
    if agent is not None and ag != agent:
        raise WireError("unknown_agent", f"message for agent {ag!r} on the key of {agent!r}")
    pv = _int(obj["policy_version"], "policy_version")
    stage = _stage(obj["stage"])
    raw = obj["arrays"]
    _check_keys(raw, frozenset(TRAJ_ARRAYS), "traj.arrays")
    limit = _max_bytes("traj", max_bytes)
    arrs = {n: decode_array(raw[n], what=f"traj.{n}", max_bytes=limit) for n in TRAJ_ARRAYS}
    t = _check_segment_arrays(ag, arrs, max_t, (obs_dims or {}).get(ag))
    eps_raw = obj["episodes"]
    if not isinstance(eps_raw, list):
        raise WireError("type", "traj.episodes: not a list")
    if len(eps_raw) > t:
        raise WireError("too_large", f"traj: {len(eps_raw)} episodes in {t} steps")
    eps = [_episode_from(e, i) for i, e in enumerate(eps_raw)]
    return aid, Segment(agent=ag, policy_version=pv, stage=stage, episodes=eps, **arrs)


def split_messages(data: bytes, max_parts: int = 16) -> list[bytes]:
    """The whole messages laid end to end in ``data``, by their frames' length fields (``[data]``
    when it is not several whole frames). The soak saw payloads that were two of our own
    trajectory messages glued together, a transport artefact; each span is then decoded and
    validated on its own (CRC included), so a sender gains nothing it could not get by sending
    them apart."""
    return split_frames(data, max_parts)


# --------------------------------------------------------------------------- architecture
def check_net_kwargs(agent: str, kwargs: Any) -> dict[str, Any]:
    """The declared architecture of ``agent``'s network, checked against the agent's spaces.

    Keys ``obs_dim, action_kind, action_dim, hidden, layers`` (and optionally ``norm_clip``);
    obs_dim and the action spec must be the agent's own (``minesar.sim.spec``), so weights
    built for another agent or another observation layout never reach a policy.
    """
    what = f"weights[{agent}].net_kwargs"
    if not isinstance(kwargs, Mapping):
        raise WireError("type", f"{what}: not a map")
    keys = set(kwargs)
    missing = _NET_KWARGS - keys
    if missing:
        raise WireError("architecture", f"{what}: missing {sorted(missing)}")
    extra = keys - _NET_KWARGS - _NET_KWARGS_OPTIONAL
    if extra:
        raise WireError("architecture", f"{what}: unknown {sorted(repr(x)[:40] for x in extra)[:5]}")
    spec = ACTION_SPECS[agent]
    out = dict(kwargs)
    if _int(kwargs["obs_dim"], what + ".obs_dim") not in allowed_obs_dims(agent):
        raise WireError("architecture", f"{what}.obs_dim: {kwargs['obs_dim']}, agent {agent!r} observes "
                                        f"{OBS_DIM[agent]} per frame, {list(allowed_obs_dims(agent))} in all")
    if kwargs["action_kind"] != spec.kind:
        raise WireError("architecture", f"{what}.action_kind: {str(kwargs['action_kind'])[:20]!r}, "
                                        f"agent {agent!r} has {spec.kind!r}")
    if _int(kwargs["action_dim"], what + ".action_dim") != spec.dim:
        raise WireError("architecture", f"{what}.action_dim: {kwargs['action_dim']}, agent {agent!r} has {spec.dim}")
    out["hidden"] = _int(kwargs["hidden"], what + ".hidden", 1, MAX_HIDDEN)
    out["layers"] = _int(kwargs["layers"], what + ".layers", 1, MAX_LAYERS)
    if "mirror" in kwargs and not _bool(kwargs["mirror"], what + ".mirror"):
        del out["mirror"]   # the form a network without the mirror declares (ActorCritic.net_kwargs)
    if "norm_clip" in kwargs:
        clip = _float(kwargs["norm_clip"], what + ".norm_clip")
        if clip <= 0:
            raise WireError("value", f"{what}.norm_clip: {clip} <= 0")
    return out


def net_layout(agent: str, net_kwargs: Mapping[str, Any]) -> dict[str, tuple[int, ...]]:
    """Every tensor name and shape of ``agent``'s ActorCritic for ``net_kwargs``
    (mirrors ``minesar.nn.networks.ActorCritic``, without torch; a test keeps them equal)."""
    kw = check_net_kwargs(agent, net_kwargs)
    d, h, n_layers = int(kw["obs_dim"]), kw["hidden"], kw["layers"]
    a = int(kw["action_dim"])
    shapes: dict[str, tuple[int, ...]] = {}
    if kw["action_kind"] == "continuous":
        shapes["log_std"] = (a,)
    shapes["trunk.gate.weight"] = (d, d)
    shapes["trunk.gate.bias"] = (d,)
    width = d
    for i in range(n_layers):
        shapes[f"trunk.body.{2 * i}.weight"] = (h, width)
        shapes[f"trunk.body.{2 * i}.bias"] = (h,)
        width = h
    shapes["policy_head.weight"] = (a, h)
    shapes["policy_head.bias"] = (a,)
    shapes["value_head.weight"] = (2, h)
    shapes["value_head.bias"] = (2,)
    return shapes


def check_net_tensors(agent: str, net: Mapping[str, np.ndarray], net_kwargs: Mapping[str, Any]) -> None:
    """Exactly the tensors the declared network has: same names, shapes and dtype float32."""
    what = f"weights[{agent}].net"
    want = net_layout(agent, net_kwargs)
    missing = [k for k in want if k not in net]
    if missing:
        raise WireError("missing_tensor", f"{what}: missing {missing[:5]}")
    extra = [k for k in net if k not in want]
    if extra:
        raise WireError("unknown_tensor", f"{what}: not in the declared network {[k[:40] for k in extra][:5]}")
    for name, shape in want.items():
        a = net[name]
        if tuple(a.shape) != shape:
            raise WireError("shape", f"{what}[{name}]: shape {tuple(a.shape)}, the declared network has {shape}")
        if a.dtype != NET_DTYPE:
            raise WireError("dtype", f"{what}[{name}]: dtype {a.dtype}, want {np.dtype(NET_DTYPE)}")


# --------------------------------------------------------------------------- weights
def _check_jsonable(v: Any, what: str, depth: int = 0) -> Any:
    if depth > MAX_KWARGS_DEPTH:
        raise WireError("too_large", f"{what}: nested deeper than {MAX_KWARGS_DEPTH}")
    if v is None or type(v) in (bool, str):
        return v
    if type(v) is int:
        if not -(2**63) <= v <= _INT_MAX:
            raise WireError("value", f"{what}: int out of range")
        return v
    if type(v) is float:
        if not math.isfinite(v):
            raise WireError("nonfinite", f"{what}: {v}")
        return v
    if isinstance(v, (list, tuple)):
        return [_check_jsonable(x, f"{what}[{i}]", depth + 1) for i, x in enumerate(v)]
    if isinstance(v, dict):
        out = {}
        for k, x in v.items():
            if not isinstance(k, str):
                raise WireError("type", f"{what}: key {type(k).__name__}, want str")
            out[k] = _check_jsonable(x, f"{what}.{k[:40]}", depth + 1)
        return out
    raise WireError("type", f"{what}: {type(v).__name__} is not json-able")


def _check_agent_weights(agent: str, net: Mapping[str, np.ndarray], norm: ObsNorm,
                         net_kwargs: Mapping[str, Any]) -> None:
    what = f"weights[{agent}]"
    if len(net) > MAX_NET_TENSORS:
        raise WireError("too_large", f"{what}.net: {len(net)} tensors > {MAX_NET_TENSORS}")
    for name, a in net.items():
        _name(name, f"{what}.net")
        if not isinstance(a, np.ndarray):
            raise WireError("type", f"{what}.net[{name}]: not an array")
    check_net_tensors(agent, net, net_kwargs)
    for name, a in net.items():
        if not is_finite(a):
            raise WireError("nonfinite", f"{what}.net[{name}]: non-finite values")
    d = int(net_kwargs["obs_dim"])   # an allowed width: check_net_tensors checked the architecture
    for nm in ("mean", "var"):
        a = getattr(norm, nm)
        if not isinstance(a, np.ndarray):
            raise WireError("type", f"{what}.obs_norm.{nm}: not an array")
        if a.dtype not in (np.float32, np.float64):
            raise WireError("dtype", f"{what}.obs_norm.{nm}: dtype {a.dtype}, want float32/float64")
        if a.shape != (d,):
            raise WireError("shape", f"{what}.obs_norm.{nm}: shape {a.shape}, want ({d},)")
        if not is_finite(a):
            raise WireError("nonfinite", f"{what}.obs_norm.{nm}: non-finite values")
    if (norm.var < 0).any():
        raise WireError("value", f"{what}.obs_norm.var: negative")
    _float(norm.count, f"{what}.obs_norm.count", lo=0.0)


def _as_agent_weights(agent: str, w: AgentWeights | Mapping[str, Any]) -> AgentWeights:
    if isinstance(w, AgentWeights):
        return w
    if not isinstance(w, Mapping):
        raise WireError("type", f"weights[{agent}]: {type(w).__name__}, want AgentWeights or map")
    _check_keys(dict(w), _AGENT_W_KEYS, f"weights[{agent}]")
    on = w["obs_norm"]
    if isinstance(on, Mapping):
        _check_keys(dict(on), _OBS_NORM_KEYS, f"weights[{agent}].obs_norm")
        on = ObsNorm(on["mean"], on["var"], on["count"])
    elif not isinstance(on, ObsNorm):
        raise WireError("type", f"weights[{agent}].obs_norm: {type(on).__name__}")
    if not isinstance(w["net"], Mapping):
        raise WireError("type", f"weights[{agent}].net: not a map")
    return AgentWeights(dict(w["net"]), w["net_kwargs"], on)


def encode_weights(run_id: str, version: int, stage: int,
                   agents: Mapping[str, AgentWeights | Mapping[str, Any]], *,
                   env: Mapping[str, Any] | None = None, pace: int | None = None,
                   max_bytes: int | None = None) -> bytes:
    """Encode the policy of each agent in ``agents`` (`AgentWeights` or a map with
    ``net`` {name: array}, ``net_kwargs`` {...}, ``obs_norm`` {mean, var, count}).
    Net values that are not numpy arrays go through ``np.asarray`` (CPU tensors work)."""
    validate_run_id(run_id)
    if not isinstance(agents, Mapping) or not agents:
        raise WireError("value", "weights: no agents")
    out: dict[str, Any] = {}
    for agent, w in agents.items():
        validate_agent(agent)
        aw = _as_agent_weights(agent, w)
        net = {k: (a if isinstance(a, np.ndarray) else np.asarray(a)) for k, a in aw.net.items()}
        mean = aw.obs_norm.mean if isinstance(aw.obs_norm.mean, np.ndarray) else np.asarray(aw.obs_norm.mean)
        var = aw.obs_norm.var if isinstance(aw.obs_norm.var, np.ndarray) else np.asarray(aw.obs_norm.var)
        norm = ObsNorm(mean, var, aw.obs_norm.count)
        if not isinstance(aw.net_kwargs, Mapping):
            raise WireError("type", f"weights[{agent}].net_kwargs: not a map")
        kwargs = _check_jsonable(dict(aw.net_kwargs), f"weights[{agent}].net_kwargs")
        _check_agent_weights(agent, net, norm, kwargs)
        out[agent] = {
            "net": {k: encode_array(a) for k, a in net.items()},
            "net_kwargs": kwargs,
            "obs_norm": {"mean": encode_array(mean), "var": encode_array(var), "count": float(norm.count)},
        }
    obj = {"v": SCHEMA_VERSION, "kind": "weights", "run_id": run_id,
           "version": _int(version, "version"), "stage": _stage(stage), "agents": out,
           "env": _env_map(env), "pace": _pace(pace)}
    return _pack(obj, "weights", max_bytes)


MAX_PACE = 2**31 - 1


def _pace(pace: Any) -> int | None:
    return None if pace is None else _int(pace, "weights.pace", 0, MAX_PACE)


def _env_map(env: Any) -> dict[str, Any] | None:
    if env is None:
        return None
    if not isinstance(env, Mapping):
        raise WireError("type", f"weights.env: {type(env).__name__}, want map or nil")
    return _check_jsonable(dict(env), "weights.env")


def decode_weights(data: bytes, run_id: str | None = None, *,
                   max_bytes: int | None = None) -> WeightsMessage:
    """Decode and validate a ``weights`` message."""
    obj = _unpack(data, "weights", max_bytes, MAX_T)
    rid = _run_id(obj["run_id"], run_id)
    version = _int(obj["version"], "version")
    stage = _stage(obj["stage"])
    raw = obj["agents"]
    if not isinstance(raw, dict):
        raise WireError("type", "weights.agents: not a map")
    if not raw:
        raise WireError("value", "weights: no agents")
    limit = _max_bytes("weights", max_bytes)
    agents: dict[str, AgentWeights] = {}
    for agent, w in raw.items():
        validate_agent(agent)
        what = f"weights[{agent}]"
        _check_keys(w, _AGENT_W_KEYS, what)
        if not isinstance(w["net"], dict):
            raise WireError("type", f"{what}.net: not a map")
        net = {}
        for name, a in w["net"].items():
            _name(name, f"{what}.net")
            net[name] = decode_array(a, what=f"{what}.net[{name[:40]}]", max_bytes=limit)
        if not isinstance(w["net_kwargs"], dict):
            raise WireError("type", f"{what}.net_kwargs: not a map")
        kwargs = _check_jsonable(w["net_kwargs"], f"{what}.net_kwargs")
        on = w["obs_norm"]
        _check_keys(on, _OBS_NORM_KEYS, f"{what}.obs_norm")
        norm = ObsNorm(
            mean=decode_array(on["mean"], what=f"{what}.obs_norm.mean", max_bytes=limit),
            var=decode_array(on["var"], what=f"{what}.obs_norm.var", max_bytes=limit),
            count=_float(on["count"], f"{what}.obs_norm.count", lo=0.0),
        )
        _check_agent_weights(agent, net, norm, kwargs)
        agents[agent] = AgentWeights(net=net, net_kwargs=kwargs, obs_norm=norm)
    return WeightsMessage(run_id=rid, version=version, stage=stage, agents=agents, env=_env_map(obj["env"]),
                         pace=_pace(obj["pace"]))


# --------------------------------------------------------------------------- status
def _extra(extra: Any) -> dict[str, float | int]:
    if not isinstance(extra, Mapping):
        raise WireError("type", "status.extra: not a map")
    if len(extra) > MAX_EXTRA:
        raise WireError("too_large", f"status.extra: {len(extra)} entries > {MAX_EXTRA}")
    out: dict[str, float | int] = {}
    for k, v in extra.items():
        _name(k, "status.extra")
        if type(v) is int or isinstance(v, np.integer):
            out[k] = _int(v, f"status.extra.{k[:40]}", -(2**63), _INT_MAX)
        else:
            out[k] = _float(v, f"status.extra.{k[:40]}")
    return out


def encode_status(run_id: str, actor_id: str, *, env_steps: int, episodes: int, sps: float,
                  policy_version: int, time: float | None = None,
                  extra: Mapping[str, float | int] | None = None,
                  max_bytes: int | None = None) -> bytes:
    """Encode an actor status; ``time`` defaults to ``time.time()``."""
    obj = {
        "v": SCHEMA_VERSION, "kind": "status",
        "run_id": validate_run_id(run_id), "actor_id": validate_actor_id(actor_id),
        "env_steps": _int(env_steps, "env_steps"), "episodes": _int(episodes, "episodes"),
        "sps": _float(sps, "sps", lo=0.0), "policy_version": _int(policy_version, "policy_version"),
        "time": _float(_time.time() if time is None else time, "time", lo=0.0),
        "extra": _extra({} if extra is None else extra),
    }
    return _pack(obj, "status", max_bytes)


def decode_status(data: bytes, run_id: str | None = None, *, actor_id: str | None = None,
                  max_bytes: int | None = None) -> StatusMessage:
    """Decode and validate a ``status`` message."""
    obj = _unpack(data, "status", max_bytes, MAX_T)
    return StatusMessage(
        run_id=_run_id(obj["run_id"], run_id),
        actor_id=_actor_id(obj["actor_id"], actor_id),
        env_steps=_int(obj["env_steps"], "env_steps"),
        episodes=_int(obj["episodes"], "episodes"),
        sps=_float(obj["sps"], "sps", lo=0.0),
        policy_version=_int(obj["policy_version"], "policy_version"),
        time=_float(obj["time"], "time", lo=0.0),
        extra=_extra(obj["extra"]),
    )
