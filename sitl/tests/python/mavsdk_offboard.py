"""MAVSDK-Python's documented offboard sequence against the PX4 mock.

Usage: mavsdk_offboard.py MOCK_UDP_PORT GRPC_PORT

Connects (udpout to the mock's udpin endpoint), waits until MAVSDK's health
says armable with a global and home position, arms, sets a first position
setpoint and starts offboard at once (no pause: PX4 accepts OFFBOARD while
the last setpoint is younger than COM_OF_LOSS_T), flies to a point, lands
and waits for the disarm. Prints one line per stage; exits non-zero with a
reason on any failure. Every wait is bounded.
"""

import asyncio
import sys

from mavsdk import System
from mavsdk.offboard import OffboardError, PositionNedYaw

LIMIT_S = 60.0


async def first(stream, pred, what):
    async def scan():
        async for item in stream:
            if pred(item):
                return item
    try:
        return await asyncio.wait_for(scan(), LIMIT_S)
    except asyncio.TimeoutError:
        raise SystemExit(f"timed out waiting for {what}")


async def main():
    port, grpc_port = int(sys.argv[1]), int(sys.argv[2])
    drone = System(port=grpc_port)
    await drone.connect(system_address=f"udpout://127.0.0.1:{port}")
    await first(drone.core.connection_state(), lambda s: s.is_connected, "connection")
    print("connected", flush=True)
    await first(drone.telemetry.health(),
                lambda h: h.is_armable and h.is_global_position_ok and h.is_home_position_ok, "armable")
    print("armable", flush=True)
    await drone.action.arm()
    print("armed", flush=True)
    await drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
    try:
        await drone.offboard.start()
    except OffboardError as e:
        raise SystemExit(f"offboard start refused: {e._result.result}")
    print("offboard started", flush=True)
    await drone.offboard.set_position_ned(PositionNedYaw(5.0, 0.0, -5.0, 0.0))

    def there(pv):
        p = pv.position
        return abs(p.north_m - 5.0) < 0.7 and abs(p.down_m + 5.0) < 0.7
    await first(drone.telemetry.position_velocity_ned(), there, "the setpoint")
    print("reached the setpoint", flush=True)
    await drone.offboard.stop()
    await drone.action.land()
    await first(drone.telemetry.armed(), lambda a: not a, "the disarm")
    print("landed and disarmed", flush=True)


if __name__ == "__main__":
    asyncio.run(main())
