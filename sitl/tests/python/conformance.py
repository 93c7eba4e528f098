"""Scripted exchanges with an ArduPilot Copter autopilot, real or mock.

Usage: conformance.py PORT_A PORT_B SPEEDUP

PORT_A and PORT_B are pymavlink connection strings of two of the
autopilot's serial ports (ArduCopter SITL: tcp:127.0.0.1:5760 and :5762; the
mock: two tcpin endpoints). The script plays one client on each, runs the
same sequence of commands in each state the daemon meets (disarmed, armed
on the ground, climbing, flying; GUIDED and not), and prints one JSON object
of what a client observes: ACK results, mode numbers, which streams arrive
on which port, where the vehicle got to. tests/conformance.rs runs it
against both and compares the objects key by key.

Times are simulated seconds: wall seconds times SPEEDUP.
"""

import json
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink
GUIDED, LOITER, RTL, LAND, STABILIZE = 4, 5, 6, 9, 0
# The telemetry whose routing is compared (ids that either side might stream).
WATCHED = {"LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "SYS_STATUS", "ATTITUDE", "EXTENDED_SYS_STATE",
           "BATTERY_STATUS", "WIND", "HOME_POSITION", "VFR_HUD"}


class Port:
    def __init__(self, url):
        self.conn = mavutil.mavlink_connection(url, source_system=255, source_component=190)
        self.seen = {}
        self.acks = []
        self.texts = []
        self.hb = None
        self.pos = None
        self.prearm = None

    def poll(self):
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                return
            t = msg.get_type()
            self.seen[t] = self.seen.get(t, 0) + 1
            if t == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.hb = msg
            elif t == "COMMAND_ACK":
                self.acks.append(msg)
            elif t == "STATUSTEXT":
                self.texts.append(msg.text)
            elif t == "LOCAL_POSITION_NED":
                self.pos = msg
            elif t == "SYS_STATUS":
                bit = M.MAV_SYS_STATUS_PREARM_CHECK
                self.prearm = [bool(msg.onboard_control_sensors_present & bit),
                               bool(msg.onboard_control_sensors_health & bit)]

    def gcs_heartbeat(self):
        self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)


class Autopilot:
    def __init__(self, a, b, speedup):
        self.a, self.b, self.speedup = Port(a), Port(b), speedup
        self.next_hb = 0.0
        self.obs = {}
        self.streaming = None

    def pump(self, sim_s, until=None):
        """Polls both ports for up to sim_s simulated seconds, or until `until()`."""
        end = time.monotonic() + sim_s / self.speedup
        while time.monotonic() < end:
            now = time.monotonic()
            if now >= self.next_hb:
                self.next_hb = now + 1.0 / self.speedup
                self.a.gcs_heartbeat()
                self.b.gcs_heartbeat()
            if self.streaming is not None and now >= self.streaming[1]:
                self.streaming[1] = now + 0.05 / self.speedup
                n, e, d = self.streaming[0]
                self.a.conn.mav.set_position_target_local_ned_send(
                    0, self.a.conn.target_system, 1, M.MAV_FRAME_LOCAL_NED, 0x0DF8, n, e, d,
                    0, 0, 0, 0, 0, 0, 0, 0)
            self.a.poll()
            self.b.poll()
            if until is not None and until():
                return True
            time.sleep(0.002)
        return False

    def command(self, cmd, *params, wait_s=3.0):
        """COMMAND_LONG on port A; the ACK's result, or 'none'."""
        p = list(params) + [0.0] * (7 - len(params))
        self.a.acks.clear()
        self.a.conn.mav.command_long_send(self.a.conn.target_system, 1, cmd, 0, *p)

        def acked():
            return any(k.command == cmd for k in self.a.acks)
        if self.pump(wait_s, acked):
            return next(k.result for k in self.a.acks if k.command == cmd)
        return "none"

    def set_mode(self, number):
        return self.command(M.MAV_CMD_DO_SET_MODE, 1, number)

    def mode(self):
        return self.a.hb.custom_mode if self.a.hb else None

    def armed(self):
        return bool(self.a.hb and self.a.hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def alt_m(self):
        return -self.a.pos.z if self.a.pos else 0.0

    def note(self, key, value):
        self.obs[key] = value
        print(f"{key}: {value}", file=sys.stderr, flush=True)

    def wait_mode(self, number, sim_s=5.0):
        return self.pump(sim_s, lambda: self.mode() == number)

    def arm_when_ready(self, limit_s=120.0):
        """GUIDED and arm, again every 2 s, until accepted; the first refusal's result."""
        first = None
        end = time.monotonic() + limit_s / self.speedup
        while time.monotonic() < end:
            self.set_mode(GUIDED)
            r = self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            if r == M.MAV_RESULT_ACCEPTED:
                return first
            first = r if first is None else first
            self.pump(2.0)
        raise SystemExit("never armed")

    def climb(self, alt_m=10.0):
        self.note_once("takeoff.armed_ground.guided", self.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m))
        if not self.pump(60.0, lambda: self.alt_m() > alt_m - 0.5):
            raise SystemExit(f"takeoff stalled at {self.alt_m():.1f} m")

    def note_once(self, key, value):
        if key not in self.obs:
            self.note(key, value)

    def wait_disarmed(self, limit_s):
        return self.pump(limit_s, lambda: not self.armed())


def main():
    ap = Autopilot(sys.argv[1], sys.argv[2], float(sys.argv[3]))
    if not ap.pump(30.0, lambda: ap.a.hb is not None and ap.b.hb is not None):
        raise SystemExit("no heartbeat on both ports")
    ap.note("heartbeat.autopilot", ap.a.hb.autopilot)
    ap.note("heartbeat.type", ap.a.hb.type)
    ap.note("mode.boot", ap.mode())

    # Streams nobody asked for, per port.
    ap.a.seen.clear(), ap.b.seen.clear()
    ap.pump(3.0)
    ap.note("unasked.port_a", sorted(WATCHED & ap.a.seen.keys()))
    ap.note("unasked.port_b", sorted(WATCHED & ap.b.seen.keys()))

    # Before the EKF has a position.
    ap.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_SYS_STATUS, 200_000)
    ap.pump(1.0, lambda: ap.a.prearm is not None)
    ap.note("prearm_bit.before_ekf", ap.a.prearm)
    ap.note("arm.before_ekf", ap.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    ap.note("arm.before_ekf.text", any(t.startswith("PreArm") or "Arm" in t for t in ap.a.texts))

    # A stream asked for on port A arrives on A only; so do its ACKs.
    ap.a.acks.clear(), ap.b.acks.clear()
    ap.note("set_message_interval.ack",
            ap.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 100_000))
    ap.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100_000)
    ap.a.seen.clear(), ap.b.seen.clear()
    ap.pump(2.0)
    ap.note("asked_on_a.arrives_on_a", "ATTITUDE" in ap.a.seen)
    ap.note("asked_on_a.arrives_on_b", "ATTITUDE" in ap.b.seen)
    ap.note("ack_of_a.arrives_on_b", bool(ap.b.acks))

    # Disarmed, not GUIDED.
    ap.note("takeoff.disarmed.stabilize", ap.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10))
    # Wait for a position, then arm in GUIDED.
    ap.pump(90.0, lambda: ap.a.pos is not None)
    ap.pump(90.0, lambda: ap.a.prearm is not None and ap.a.prearm[1])
    ap.note("prearm_bit.ready", ap.a.prearm)
    ap.arm_when_ready()
    ap.note("mode.guided", ap.mode() if ap.wait_mode(GUIDED) else "not switched")
    ap.note("arm.guided.armed", ap.pump(2.0, ap.armed))
    ap.climb()
    ap.note("takeoff.reached_m", round(ap.alt_m()))

    # Flying in GUIDED.
    ap.note("takeoff.flying", ap.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10))
    ap.note("arm.flying", ap.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    ap.note("disarm.flying", ap.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0))
    ap.note("set_guided.flying", ap.set_mode(GUIDED))
    ap.note("set_loiter.flying", ap.set_mode(LOITER))
    ap.note("mode.loiter", ap.mode() if ap.wait_mode(LOITER) else "not switched")
    ap.note("takeoff.flying.loiter", ap.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10))
    ap.note("set_guided.from_loiter", ap.set_mode(GUIDED))
    ap.note("land.flying", ap.command(M.MAV_CMD_NAV_LAND))
    ap.note("mode.land", ap.mode() if ap.wait_mode(LAND) else "not switched")
    ap.note("land.disarmed", ap.wait_disarmed(90.0))

    # Take-off while position targets stream.
    ap.arm_when_ready()
    ap.streaming = [(0.0, 0.0, -10.0), 0.0]
    ap.pump(1.0)
    ap.note("takeoff.with_stream", ap.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10))
    ap.pump(6.0)
    ap.note("takeoff.with_stream.alt_m", round(ap.alt_m()))
    ap.note("takeoff.with_stream.disarmed", ap.wait_disarmed(20.0))
    ap.streaming = None

    # Climbing, then RTL.
    ap.pump(2.0)
    ap.arm_when_ready()
    ap.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)
    ap.pump(30.0, lambda: ap.alt_m() > 3.0)
    ap.note("set_guided.climbing", ap.set_mode(GUIDED))
    ap.note("takeoff.climbing", ap.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10))
    ap.pump(60.0, lambda: ap.alt_m() > 9.5)
    ap.note("rtl.flying", ap.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH))
    ap.note("mode.rtl", ap.mode() if ap.wait_mode(RTL) else "not switched")
    ap.note("rtl.disarmed", ap.wait_disarmed(120.0))
    ap.note("mode.after_rtl", ap.mode())
    print(json.dumps(ap.obs, sort_keys=True))


if __name__ == "__main__":
    main()
