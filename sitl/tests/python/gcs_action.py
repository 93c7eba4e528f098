"""One ground-station action on a real or mock autopilot, for the tests.

Usage:
  gcs_action.py URL SPEEDUP loiter HOLD_S   switch to LOITER (ArduPilot mode 5)
      until the heartbeat shows it, then watch HOLD_S simulated seconds that
      nobody switches it back; prints "held LOITER".
  gcs_action.py URL SPEEDUP param NAME VALUE   set a parameter until the
      autopilot echoes it; prints "set NAME".
"""

import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink


def main():
    url, speedup, action = sys.argv[1], float(sys.argv[2]), sys.argv[3]
    conn = mavutil.mavlink_connection(url, source_system=255, source_component=190)
    hb = conn.wait_heartbeat(timeout=30)
    if hb is None:
        raise SystemExit("no heartbeat")

    def pump(sim_s, until):
        end = time.monotonic() + sim_s / speedup
        next_hb = 0.0
        while time.monotonic() < end:
            if time.monotonic() >= next_hb:
                next_hb = time.monotonic() + 1.0 / speedup
                conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
            msg = conn.recv_match(blocking=True, timeout=0.05)
            if msg is not None and until(msg):
                return msg
        return None

    if action == "loiter":
        hold_s = float(sys.argv[4])
        for _ in range(10):
            conn.mav.command_long_send(conn.target_system, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 5, 0, 0, 0, 0, 0)
            if pump(2.0, lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                    and m.custom_mode == 5):
                break
        else:
            raise SystemExit("LOITER not confirmed")
        left = pump(hold_s, lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                    and m.custom_mode != 5)
        if left is not None:
            raise SystemExit(f"mode changed away from LOITER to {left.custom_mode}")
        print("held LOITER", flush=True)
    elif action == "param":
        name, value = sys.argv[4], float(sys.argv[5])
        for _ in range(10):
            conn.mav.param_set_send(conn.target_system, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
            got = pump(2.0, lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name)
            if got is not None and abs(got.param_value - value) < 1e-3:
                print(f"set {name}", flush=True)
                return
        raise SystemExit(f"{name} not echoed")
    else:
        raise SystemExit(f"unknown action {action}")


if __name__ == "__main__":
    main()
