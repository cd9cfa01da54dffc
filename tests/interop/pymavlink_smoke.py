#!/usr/bin/env python3
"""Manual interoperability check of the bundled SITL with pymavlink (pip install pymavlink).

    sitl-sim --vehicles 1 --flavour px4 --bind-base 25580 --remote-base 25540 --duration 60 &
    python3 tests/interop/pymavlink_smoke.py 25540

Exits non-zero when pymavlink does not see a normal PX4 vehicle: heartbeat, positions,
takeoff to 2.5 m in AUTO.LOITER, LAND acknowledged.
"""
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

port = int(sys.argv[1]) if len(sys.argv) > 1 else 14540
m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
hb = m.wait_heartbeat(timeout=10)
assert hb is not None, "no heartbeat"
assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4 and hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
assert m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=3) is not None, "no positions"
time.sleep(4.0)  # boot delay: the position estimate becomes ready
nan = float("nan")
m.mav.command_long_send(m.target_system, 1, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, nan, nan, nan, nan)
ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
assert ack is not None and ack.result == 0, ack
m.arducopter_arm()
ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
assert ack is not None and ack.result == 0, ack
end = time.time() + 12
while time.time() < end and m.flightmode != "LOITER" or not m.motors_armed():
    m.recv_match(type="HEARTBEAT", blocking=True, timeout=2)
    if time.time() > end:
        break
lpn = m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=3)
assert abs(-lpn.z - 2.5) < 0.3, lpn
print("mode", m.flightmode, "altitude", -lpn.z)
m.set_mode("LAND")
ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
assert ack is not None and ack.result == 0, ack
print("pymavlink smoke test passed")
