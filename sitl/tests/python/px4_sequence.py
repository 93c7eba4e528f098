"""Fly the PX4 personality of plumepilot-sitl with pymavlink, as an
off-the-shelf PX4 offboard client would: connect, read position and flight
mode, arm, start offboard, move to a setpoint, stop offboard, land, disarm.

Usage: px4_sequence.py PATH_TO_plumepilot-sitl
Exits 0 when every step passed; every wait is bounded.
"""

import os
import subprocess
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

SPEEDUP = 5.0
WAIT_S = 30.0


def fail(msg):
    print(f"FAIL: {msg}", flush=True)
    sys.exit(1)


def main():
    sitl_bin = sys.argv[1]
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
    port = conn.port.getsockname()[1]
    sitl = subprocess.Popen(
        [sitl_bin, "--mavlink", f"udpout:127.0.0.1:{port}", "--autopilot", "px4",
         "--speedup", str(SPEEDUP), "--duration-s", "3000"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        run(conn)
    finally:
        sitl.terminate()
        try:
            sitl.wait(timeout=10)
        except subprocess.TimeoutExpired:
            sitl.kill()
    print("pymavlink PX4 sequence: 1 passed, 0 failed", flush=True)


class Pump:
    """Streams the offboard setpoint at 50 Hz wall (10 Hz simulated) while
    reading what the vehicle sends."""

    def __init__(self, conn):
        self.conn = conn
        self.setpoint = None
        self.last = {}
        self.backlog = []  # messages seen while waiting for an ACK

    def step(self):
        if self.setpoint is not None:
            n, e, d = self.setpoint
            self.conn.mav.set_position_target_local_ned_send(
                0, self.conn.target_system, self.conn.target_component,
                mavutil.mavlink.MAV_FRAME_LOCAL_NED, 0x0DF8, n, e, d, 0, 0, 0, 0, 0, 0, 0, 0)
        end = time.monotonic() + 0.02
        while time.monotonic() < end:
            msg = self.conn.recv_match(blocking=True, timeout=max(0.0, end - time.monotonic()))
            if msg is not None:
                self.last[msg.get_type()] = msg
                yield msg

    def until(self, what, pred):
        backlog, self.backlog = self.backlog, []
        for msg in backlog:
            if pred(msg):
                return msg
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:
            for msg in self.step():
                if pred(msg):
                    return msg
        fail(f"timed out waiting for {what}")

    def command(self, command, params, what):
        params = list(params) + [0.0] * (7 - len(params))
        for confirmation in range(10):
            self.conn.mav.command_long_send(self.conn.target_system, self.conn.target_component,
                                            command, confirmation, *params)
            deadline = time.monotonic() + 0.5
            while time.monotonic() < deadline:
                for msg in self.step():
                    if msg.get_type() == "COMMAND_ACK" and msg.command == command:
                        return msg.result
                    self.backlog.append(msg)
        fail(f"no COMMAND_ACK for {what}")


def px4_mode(conn):
    return conn.flightmode


def run(conn):
    hb = conn.wait_heartbeat(timeout=WAIT_S)
    if hb is None:
        fail("no heartbeat")
    if hb.autopilot != mavutil.mavlink.MAV_AUTOPILOT_PX4:
        fail(f"autopilot {hb.autopilot} is not PX4")
    print(f"connected to system {conn.target_system}, mode {conn.flightmode}", flush=True)
    if conn.flightmode != "POSCTL":
        fail(f"boot mode {conn.flightmode}")
    pump = Pump(conn)
    pos = pump.until("GLOBAL_POSITION_INT", lambda m: m.get_type() == "GLOBAL_POSITION_INT")
    print(f"position lat={pos.lat / 1e7:.6f} lon={pos.lon / 1e7:.6f}", flush=True)
    result = pump.command(mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE,
                          [mavutil.mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION], "REQUEST_MESSAGE")
    if result != mavutil.mavlink.MAV_RESULT_ACCEPTED:
        fail(f"REQUEST_MESSAGE result {result}")
    pump.until("AUTOPILOT_VERSION", lambda m: m.get_type() == "AUTOPILOT_VERSION")
    pump.until("HOME_POSITION", lambda m: m.get_type() == "HOME_POSITION")
    pump.until("EXTENDED_SYS_STATE", lambda m: m.get_type() == "EXTENDED_SYS_STATE")

    # Stream the setpoint for a while before asking for OFFBOARD.
    pump.setpoint = (0.0, 0.0, -5.0)
    t_end = time.monotonic() + 0.5
    while time.monotonic() < t_end:
        list(pump.step())
    mode = conn.mode_mapping()["OFFBOARD"]
    result = pump.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, [1, mode[1], mode[2]], "OFFBOARD")
    if result != mavutil.mavlink.MAV_RESULT_ACCEPTED:
        fail(f"OFFBOARD result {result}")
    pump.until("OFFBOARD", lambda m: m.get_type() == "HEARTBEAT" and conn.flightmode == "OFFBOARD")
    result = pump.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1], "arm")
    if result != mavutil.mavlink.MAV_RESULT_ACCEPTED:
        fail(f"arm result {result}")
    pump.until("armed", lambda m: m.get_type() == "HEARTBEAT" and conn.motors_armed())
    pump.until("climb", lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -4.5)
    pump.setpoint = (8.0, -6.0, -5.0)
    pump.until("setpoint reached", lambda m: m.get_type() == "LOCAL_POSITION_NED"
               and abs(m.x - 8.0) < 0.5 and abs(m.y + 6.0) < 0.5)
    print("reached the setpoint", flush=True)

    # Stop offboard (back to position control), then land and disarm.
    posctl = conn.mode_mapping()["POSCTL"]
    result = pump.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, [1, posctl[1], posctl[2]], "POSCTL")
    if result != mavutil.mavlink.MAV_RESULT_ACCEPTED:
        fail(f"POSCTL result {result}")
    pump.setpoint = None
    result = pump.command(mavutil.mavlink.MAV_CMD_NAV_LAND, [], "land")
    if result != mavutil.mavlink.MAV_RESULT_ACCEPTED:
        fail(f"land result {result}")
    pump.until("landed", lambda m: m.get_type() == "EXTENDED_SYS_STATE"
               and m.landed_state == mavutil.mavlink.MAV_LANDED_STATE_ON_GROUND)
    result = pump.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [0], "disarm")
    if result != mavutil.mavlink.MAV_RESULT_ACCEPTED:
        fail(f"disarm result {result}")
    pump.until("disarmed", lambda m: m.get_type() == "HEARTBEAT" and not conn.motors_armed())
    print("landed and disarmed", flush=True)


if __name__ == "__main__":
    main()
