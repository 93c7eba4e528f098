"""A TCP relay that cuts its connection once, for the link-drop test.

Usage: tcp_cut.py LISTEN_PORT TARGET_PORT TRIGGER_FILE

Listens on 127.0.0.1:LISTEN_PORT and relays each client to
127.0.0.1:TARGET_PORT. When TRIGGER_FILE appears, it closes the client and
the upstream connection once (as a dropped radio or a cable pulled), then
accepts the next client as before. Ends when the client side closes after
the cut, or after an hour.
"""

import asyncio
import os
import sys


async def main():
    listen, target, trigger = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    state = {"cut": False, "clients": 0}

    async def pipe(reader, writer):
        try:
            while True:
                data = await reader.read(65536)
                if not data:
                    break
                writer.write(data)
                await writer.drain()
        except (ConnectionError, asyncio.CancelledError):
            pass

    async def handle(client_r, client_w):
        state["clients"] += 1
        print(f"client {state['clients']}", flush=True)
        try:
            up_r, up_w = await asyncio.open_connection("127.0.0.1", target)
        except OSError:
            client_w.close()
            return
        tasks = [asyncio.create_task(pipe(client_r, up_w)), asyncio.create_task(pipe(up_r, client_w))]
        while not any(t.done() for t in tasks):
            if not state["cut"] and os.path.exists(trigger):
                state["cut"] = True
                print("cut", flush=True)
                break
            await asyncio.sleep(0.02)
        for t in tasks:
            t.cancel()
        for w in (client_w, up_w):
            w.close()

    server = await asyncio.start_server(handle, "127.0.0.1", listen)
    print("listening", flush=True)
    async with server:
        await asyncio.sleep(3600)


if __name__ == "__main__":
    asyncio.run(main())
