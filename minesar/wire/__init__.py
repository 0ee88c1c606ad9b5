"""minesar.wire: msgpack message schemas + validation, Zenoh topic and session helpers.

Imports numpy and msgpack only; Zenoh lives in `minesar.wire.session` (import it
explicitly, in spawn-started processes). Never imports torch. `minesar.wire.policy_state`
turns policy states (`minesar.nn.Policy`'s) into the wire's `AgentWeights` and back.
"""
from minesar.wire.arrays import ALLOWED_DTYPES, decode_array, encode_array
from minesar.wire.counters import DropCounter
from minesar.wire.errors import REASONS, WireError
from minesar.wire.messages import (
    MAX_MESSAGE_BYTES,
    MAX_T,
    SCHEMA_VERSION,
    AgentWeights,
    ObsNorm,
    StatusMessage,
    WeightsMessage,
    decode_segment,
    split_messages,
    decode_status,
    decode_weights,
    encode_segment,
    encode_status,
    encode_weights,
)
from minesar.wire.topics import (
    alive_key,
    alive_sub_key,
    parse_actor_key,
    parse_key,
    parse_traj_key,
    stats_key,
    stats_sub_key,
    traj_key,
    traj_sub_key,
    weights_key,
)

__all__ = [
    "ALLOWED_DTYPES", "decode_array", "encode_array", "DropCounter", "REASONS", "WireError",
    "MAX_MESSAGE_BYTES", "MAX_T", "SCHEMA_VERSION", "AgentWeights", "ObsNorm", "StatusMessage",
    "WeightsMessage", "decode_segment", "split_messages", "decode_status", "decode_weights", "encode_segment",
    "encode_status", "encode_weights", "alive_key", "alive_sub_key", "parse_actor_key", "parse_key",
    "parse_traj_key", "stats_key", "stats_sub_key", "traj_key", "traj_sub_key", "weights_key",
]
