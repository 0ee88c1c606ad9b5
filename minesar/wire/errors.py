"""The one exception every wire decoder raises.

A receiver catches `WireError`, counts ``err.reason`` (a short stable key, see
`REASONS`) and drops the message; it never crashes on a bad message.
"""
from __future__ import annotations

# Stable reason keys (used as metric labels; append, never rename).
REASONS: tuple[str, ...] = (
    "msgpack",         # not parseable msgpack, trailing bytes, or a parser limit hit
    "too_large",       # message, array, string or list above its size cap
    "schema_version",  # missing or unsupported schema version
    "kind",            # wrong or unknown message kind
    "missing_key",     # a required key is absent
    "unknown_key",     # a key the schema does not define
    "type",            # a value of the wrong type
    "dtype",           # an array dtype not allowed or not the one expected
    "shape",           # an array shape inconsistent with its data or with the agent's spaces
    "nonfinite",       # NaN or inf where a finite number is required
    "value",           # a value out of its range (negative count, action index, stage, ...)
    "length",          # segment length outside 1..max_t
    "unknown_agent",   # agent name not in minesar.sim.spec.AGENTS
    "run_id",          # malformed run id, or not the run this receiver serves
    "actor_id",        # malformed actor id, or not the one named by the key
    "key",             # a Zenoh key expression that does not parse
    "architecture",    # weights: declared network (net_kwargs) not the agent's, or unknown keys
    "missing_tensor",  # weights: a tensor of the declared network is absent
    "unknown_tensor",  # weights: a tensor the declared network does not have
    "install",         # weights passed the wire check but the receiving policy refused them
    "header",          # the frame's header (minesar.wire.frame): magic, kind code, flags or length wrong
    "checksum",        # the frame's CRC32C does not match the message: damaged in transit
    "trailing",        # bytes after one whole message (several glued together: the learner splits those)
    # receivers' bounds (learner/service.py, actors/actor.py): a well-formed message it will not keep
    "unknown_actor",   # no liveliness token within the grace
    "held_bytes",      # the bytes held for actors without a token are at their bound
    "held_ids",        # as many actors without a token are held as the bound allows
    "too_many_actors",  # a liveliness token beyond the members bound
    "status_ids",      # a status from an actor beyond the status table's bound
    "superseded",      # weights replaced by newer ones before the actor read them (not an error)
)


class WireError(ValueError):
    """A message that must be dropped. ``reason`` is a key of `REASONS`."""

    def __init__(self, reason: str, detail: str = "") -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}" if detail else reason)

    def __reduce__(self):  # picklable across processes
        return (type(self), (self.reason, self.detail))
