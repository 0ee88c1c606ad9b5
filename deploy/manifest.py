"""The policy manifest: everything a MAVLink vehicle's companion needs to fly exported models.

Schema ``minesar.policy-manifest`` version 1 (documented field by field in docs/deploy.md).
The manifest is written by ``deploy.export`` and read by ``deploy.fly``; both sides build it
from or check it against ``minesar.sim.spec``, so a bridge never feeds a model an observation
laid out differently from the one it was trained on. Torch-free.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Mapping

from minesar.mavlink.commands import TYPE_MASK_IGNORE_ATTITUDE, CommandScales
from minesar.mavlink.ids import AUTOPILOT_COMPONENT, UAV_SYSTEM_ID, UGV_SYSTEM_ID
from minesar.mavlink.ugv_setpoint import UGV_FRAME, UGV_TYPE_MASK
from minesar.mavlink.observation import SensorGeometry
from minesar.sim.history import HISTORY_AGENTS, ONE_FRAME, HistoryError, check_history_steps
from minesar.sim.spec import (OBS_DIM, OBS_SLICES, UAV_ACTION_NAMES, UAV_DOWN_BEAM_ANGLES_DEG,
                              UAV_FORWARD_BEAM_ANGLES_DEG, UGV_ACTIONS, UGV_BEAM_ANGLES_DEG, UGV_NUM_ACTIONS)

SCHEMA = "minesar.policy-manifest"
SCHEMA_VERSION = 1

# The MAVLink contract lives in minesar.mavlink; the manifest states it from there (and keeps
# these names for its readers): the UGV setpoint's frame and mask, the vehicles' ids.
__all__ = ["AUTOPILOT_COMPONENT", "UAV_SYSTEM_ID", "UGV_SYSTEM_ID", "UGV_FRAME", "UGV_TYPE_MASK", "SCHEMA",
           "SCHEMA_VERSION", "ManifestError", "observation_fields", "action_mapping", "sha256_file",
           "load_manifest", "ugv_command_table"]


class ManifestError(ValueError):
    """A manifest or model folder that this code cannot fly."""


def _field(name: str, agent: str, units: str, scaling: str, source: dict[str, Any]) -> dict[str, Any]:
    sl = OBS_SLICES[agent][name]
    return {"name": name, "index": [sl.start, sl.stop], "units": units, "scaling": scaling, "source": source}


def observation_fields(agent: str, g: SensorGeometry) -> list[dict[str, Any]]:
    """The observation of ``agent`` field by field: index range, units, scaling, MAVLink source."""
    if agent == "uav":
        return [
            _field("forward_ranges", "uav", "fraction of range",
                   f"distance_m / {g.uav_forward_range}, clipped to 1 (1 = nothing within range)",
                   {"message": "OBSTACLE_DISTANCE", "id": 330, "field": "distances", "wire_units": "cm",
                    "frame": "MAV_FRAME_BODY_FRD", "increment_deg": 5.0, "angle_offset_deg": 0.0,
                    "beam_angles_deg": list(UAV_FORWARD_BEAM_ANGLES_DEG),
                    "note": "angles clockwise from the nose; max_distance + 1 = nothing within range"}),
            _field("down_ranges", "uav", "fraction of range",
                   f"3-D distance_m / {g.uav_down_range}, clipped to 1",
                   {"message": "DISTANCE_SENSOR", "id": 132, "field": "current_distance", "wire_units": "cm",
                    "sensor_id": "beam index 0..6", "orientation": "MAV_SENSOR_ROTATION_CUSTOM (quaternion = beam)",
                    "beam_azimuths_deg": list(UAV_DOWN_BEAM_ANGLES_DEG), "tilt_deg": g.down_beam_tilt_deg}),
            _field("down_victim", "uav", "0/1", "1 where the down beam sees the victim",
                   {"message": "LANDING_TARGET", "id": 149, "field": "angle_x, angle_y",
                    "rule": "a LANDING_TARGET of the same tick whose direction is the beam's (0.5 deg)"}),
            _field("position", "uav", "m", "x, y, altitude (= -z), no scaling",
                   {"message": "LOCAL_POSITION_NED", "id": 32, "field": "x, y, -z"}),
            _field("quaternion", "uav", "unit quaternion", "w, x, y, z body FRD -> local NED, no scaling",
                   {"message": "ATTITUDE_QUATERNION", "id": 31, "field": "q1, q2, q3, q4"}),
            _field("prev_action", "uav", "action units [-1, 1]", "the action output at the previous tick (0 at start)",
                   {"message": None, "field": "the bridge's own last output"}),
        ]
    if agent == "ugv":
        return [
            _field("ranges", "ugv", "fraction of range",
                   f"distance_m / {g.ugv_lidar_range}, clipped to 1 (1 = nothing within range)",
                   {"message": "OBSTACLE_DISTANCE", "id": 330, "field": "distances", "wire_units": "cm",
                    "frame": "MAV_FRAME_BODY_FRD", "increment_deg": 5.0, "angle_offset_deg": 0.0,
                    "beam_angles_deg": list(UGV_BEAM_ANGLES_DEG)}),
            _field("uav_rel", "ugv", "m", "R(-yaw_ugv) (p_uav - p_ugv), planar, UGV body frame (x fwd, y right)",
                   {"message": "LOCAL_POSITION_NED", "id": 32, "field": "x, y of both vehicles (one local origin)"}),
            _field("uav_bearing", "ugv", "pi rad", "atan2(uav_rel.y, uav_rel.x) / pi in [-1, 1]",
                   {"message": "LOCAL_POSITION_NED", "id": 32, "field": "derived from uav_rel"}),
            _field("position", "ugv", "m", "x, y, no scaling", {"message": "LOCAL_POSITION_NED", "id": 32, "field": "x, y"}),
            _field("heading", "ugv", "1", "cos(yaw), sin(yaw)", {"message": "ATTITUDE", "id": 30, "field": "yaw"}),
            _field("prev_action", "ugv", "one-hot", "Table I index sent at the previous tick (all zero at start)",
                   {"message": None, "field": "the bridge's own last output"}),
        ]
    raise ManifestError(f"unknown agent {agent!r}")


def action_mapping(agent: str, scales: CommandScales, ugv_turn_rate: float, ugv_speed_scale: float) -> dict[str, Any]:
    """How the model's output becomes the MAVLink setpoint."""
    if agent == "uav":
        return {
            "output": {"name": "action", "dtype": "float32", "shape": ["N", 4], "range": [-1.0, 1.0],
                       "components": list(UAV_ACTION_NAMES)},
            "message": "SET_ATTITUDE_TARGET", "id": 82, "type_mask": TYPE_MASK_IGNORE_ATTITUDE,
            "q": [1.0, 0.0, 0.0, 0.0],
            "fields": {"body_roll_rate": "action[0] * max_roll_rate (rad/s)",
                       "body_pitch_rate": "action[1] * max_pitch_rate (rad/s)",
                       "body_yaw_rate": "action[2] * max_yaw_rate (rad/s)",
                       "thrust": "(action[3] + 1) / 2, collective 0..1; hover_thrust balances gravity when level"},
            "command_scales": scales.to_dict(),
            "autopilot_notes": {"px4": "OFFBOARD mode, setpoints above 2 Hz (COM_OF_LOSS_T failsafe)",
                                "ardupilot": "GUIDED / GUIDED_NOGPS; thrust as thrust needs GUID_OPTIONS bit 3"},
        }
    if agent == "ugv":
        return {
            "output": {"name": "action", "dtype": "int64", "shape": ["N"], "range": [0, UGV_NUM_ACTIONS - 1],
                       "meaning": "Table I action index (paper's id = index + 1)"},
            "message": "SET_POSITION_TARGET_LOCAL_NED", "id": 84, "coordinate_frame": UGV_FRAME,
            "coordinate_frame_name": "MAV_FRAME_BODY_NED", "type_mask": UGV_TYPE_MASK,
            "fields": "vx = speed (m/s, body forward), vy = vz = 0, yaw_rate (rad/s, positive = right)",
            "commands": [{"index": i, "paper_id": i + 1, "vx": speed * ugv_speed_scale,
                          "yaw_rate": turn * ugv_turn_rate} for i, (speed, turn) in enumerate(UGV_ACTIONS)],
        }
    raise ManifestError(f"unknown agent {agent!r}")


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def history_steps(manifest: Mapping[str, Any], agent: str = "uav") -> tuple[int, ...]:
    """The ages (control steps) of the frames ``agent``'s model takes stacked, newest first; (0,)
    when the manifest names none (a one-frame policy, every manifest before observation history)."""
    steps = manifest["agents"][agent].get("history_steps")
    return ONE_FRAME if steps is None else tuple(steps)


def load_manifest(directory: str | Path, check_hashes: bool = True) -> dict[str, Any]:
    """Read and check ``DIR/manifest.json``: schema, observation layout against this code, hashes."""
    d = Path(directory)
    path = d / "manifest.json"
    if not path.is_file():
        raise ManifestError(f"{d}: no manifest.json (export with python -m deploy.export)")
    try:
        m = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ManifestError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(m, dict) or m.get("schema") != SCHEMA:
        raise ManifestError(f"{path}: not a MineSAR policy manifest (schema {m.get('schema') if isinstance(m, dict) else None!r})")
    if m.get("schema_version") != SCHEMA_VERSION:
        raise ManifestError(f"{path}: schema_version {m.get('schema_version')!r}, this code reads {SCHEMA_VERSION}")
    agents = m.get("agents")
    if not isinstance(agents, dict) or "uav" not in agents:
        raise ManifestError(f"{path}: agents must hold at least 'uav'")
    try:
        geom = SensorGeometry.from_dict(m["sensors"])
        CommandScales.from_dict(agents["uav"]["action"]["command_scales"])
        float(m["control_hz"])
    except (KeyError, TypeError, ValueError) as e:
        raise ManifestError(f"{path}: bad or missing field ({e})") from None
    for agent, spec in agents.items():
        if agent not in OBS_DIM:
            raise ManifestError(f"{path}: unknown agent {agent!r}")
        want = [(f["name"], f["index"]) for f in observation_fields(agent, geom)]
        got = [(f.get("name"), f.get("index")) for f in spec.get("observation", [])]
        if got != want:
            raise ManifestError(f"{path}: {agent} observation layout {got} differs from this code's {want}")
        if "history_steps" in spec:
            if agent not in HISTORY_AGENTS:
                raise ManifestError(f"{path}: {agent} observes one frame, the manifest gives history_steps")
            try:
                check_history_steps(spec["history_steps"], f"{agent}.history_steps")
            except HistoryError as e:
                raise ManifestError(f"{path}: {e}") from None
        model = spec.get("model", {})
        width = OBS_DIM[agent] * len(history_steps(m, agent))
        shape = model.get("input", {}).get("shape")
        if shape is not None and list(shape)[-1:] != [width]:
            raise ManifestError(f"{path}: {agent} model input {shape}, its observation is {width} wide")
        f = d / str(model.get("file", ""))
        if not f.is_file():
            raise ManifestError(f"{path}: {agent} model file {model.get('file')!r} not found")
        if check_hashes and sha256_file(f) != model.get("sha256"):
            raise ManifestError(f"{f}: sha256 does not match the manifest (file changed after export)")
    return m


def ugv_command_table(manifest: Mapping[str, Any]) -> list[tuple[float, float]]:
    """(vx, yaw_rate) per UGV action index, from the manifest."""
    cmds = manifest["agents"]["ugv"]["action"]["commands"]
    table = sorted(((int(c["index"]), float(c["vx"]), float(c["yaw_rate"])) for c in cmds))
    if [i for i, _, _ in table] != list(range(UGV_NUM_ACTIONS)):
        raise ManifestError(f"manifest: UGV commands must cover indices 0..{UGV_NUM_ACTIONS - 1}")
    return [(v, w) for _, v, w in table]
