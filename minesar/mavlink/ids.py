"""Who is who on the MineSAR MAVLink links: the system and component ids every side uses.

One place for them, so the SITL, the simulated vehicles, the JSON physics backend, the flight
bridge and the policy manifest cannot drift apart. Values follow MAVLink's conventions
(component ids from ``MAV_COMPONENT``): the autopilot of a vehicle is component 1, a companion
computer ``MAV_COMP_ID_ONBOARD_COMPUTER`` (191), a peripheral sensor ``MAV_COMP_ID_PERIPHERAL``
(158); 255 is the conventional id of a ground-side controller.
"""
from __future__ import annotations

from ._link import mavlink2

__all__ = [
    "UAV_SYSTEM_ID",
    "UGV_SYSTEM_ID",
    "AUTOPILOT_COMPONENT",
    "BRIDGE_SYSTEM_ID",
    "BRIDGE_COMPONENT",
    "SENSOR_COMPONENT",
    "WORLD_SYSTEM_ID",
    "WORLD_COMPONENT",
    "SYSTEM_IDS",
]

UAV_SYSTEM_ID = 1          # the UAV's autopilot (PX4's and ArduPilot's default MAV_SYS_ID / SYSID_THISMAV)
UGV_SYSTEM_ID = 2          # the UGV's autopilot
AUTOPILOT_COMPONENT = mavlink2.MAV_COMP_ID_AUTOPILOT1  # 1
BRIDGE_SYSTEM_ID = 255     # the flight bridge (a companion / ground-side controller)
BRIDGE_COMPONENT = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
SENSOR_COMPONENT = mavlink2.MAV_COMP_ID_PERIPHERAL  # 158: the UAV's mine sensors (deploy.mine_json)
WORLD_SYSTEM_ID = 245      # the JSON physics world's own id on the autopilot link (deploy.mine_json)
WORLD_COMPONENT = mavlink2.MAV_COMP_ID_USER1  # 25

SYSTEM_IDS: dict[str, int] = {"uav": UAV_SYSTEM_ID, "ugv": UGV_SYSTEM_ID}  # by agent name
