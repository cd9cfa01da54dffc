#!/usr/bin/env python3
"""Manual interoperability check of the bundled SITL with MAVSDK 4 (pip install mavsdk).

    sitl-sim --vehicles 1 --flavour px4 --bind-base 26580 --remote-base 26540 --duration 90 &
    python3 tests/interop/mavsdk_smoke.py 26540
    sitl-sim --vehicles 1 --flavour ardupilot --remote-base 26550 --boot-delay 3 --duration 90 &
    python3 tests/interop/mavsdk_smoke.py 26550

Discovery, AUTOPILOT_VERSION, a parameter set (takeoff altitude), arm, takeoff, offboard
velocity (GUIDED on ArduPilot), stop, land and the automatic disarm.
"""
import sys
import time

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.info import Info
from mavsdk.plugins.offboard import Offboard, VelocityNedYaw
from mavsdk.plugins.telemetry import Telemetry

port = int(sys.argv[1]) if len(sys.argv) > 1 else 14540
m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
m.add_any_connection(f"udpin://0.0.0.0:{port}")
s = m.first_autopilot(10.0)
assert s is not None, "no autopilot discovered"
t, a, o, info = Telemetry(s), Action(s), Offboard(s), Info(s)
t.subscribe_position(lambda p, u: None)
t.set_rate_position(5.0)
print("version", info.get_version())
time.sleep(6.0)  # boot delay
a.set_takeoff_altitude(3.0)
a.arm()
a.takeoff()
time.sleep(10)
alt = t.position().relative_altitude_m
print("altitude", alt, "mode", t.flight_mode())
assert abs(alt - 3.0) < 0.3, alt
o.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 0.0))
# PX4 takes the offboard signal as valid only after about a second of set-points (MAVSDK
# re-sends the last one at 20 Hz meanwhile); ArduPilot does not care.
time.sleep(1.5)
o.start()
time.sleep(3)
v = t.velocity_ned()
print("offboard velocity", v, "mode", t.flight_mode())
assert abs(v.north_m_s - 1.0) < 0.05, v
o.stop()
a.land()
end = time.time() + 20
while time.time() < end and t.armed():
    time.sleep(0.5)
assert not t.armed(), "still armed after landing"
print("MAVSDK smoke test passed")
