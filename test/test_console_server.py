"""The console server in process: its WebSocket protocol, liveness and the origin check.

A recording stand-in for the shore station (the station itself is tested with the link);
real aiohttp server and client on 127.0.0.1.
"""

import asyncio
import time

import aiohttp
import pytest

from watercraft_control.core.link.shore_view import ShoreView
from watercraft_control.shore.console.liveness import ConsoleLiveness
from watercraft_control.shore.console.server import ConsoleServer


class RecordingStation:
    def __init__(self, relay=True):
        self.calls = []
        self.heartbeat = None
        self.relay = relay

    def set_heartbeat(self, on):
        self.heartbeat = on
        self.calls.append(('heartbeat', on))

    def kill(self):
        self.calls.append(('kill',))

    def neutral(self):
        self.calls.append(('neutral',))

    def drive(self, surge, yaw):
        self.calls.append(('drive', surge, yaw))

    def set_relay(self, closed):
        self.relay = closed
        self.calls.append(('relay', closed))

    def rearm(self):
        self.calls.append(('rearm',))
        return False, 'rearm refused: relay open'

    def state(self):
        return ShoreView(1).snapshot(time.monotonic(), relay_closed=self.relay)


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 30))


async def _with_server(station, body, **kwargs):
    server = ConsoleServer(station, port=0, log=lambda *a, **k: None, **kwargs)
    await server.start_async()
    try:
        async with aiohttp.ClientSession() as session:
            await body(server, session)
    finally:
        await server.stop_async()


async def _until(predicate, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        await asyncio.sleep(0.02)
    return predicate()


def test_the_page_is_served_with_its_files():
    async def body(server, session):
        async with session.get(server.url) as resp:
            assert resp.status == 200 and 'KILL' in await resp.text()
        for name in ('console.js', 'console.css'):
            async with session.get(server.url + 'static/' + name) as resp:
                assert resp.status == 200
    run(_with_server(RecordingStation(), body))


def test_a_cross_site_websocket_is_refused():
    async def body(server, session):
        with pytest.raises(aiohttp.WSServerHandshakeError) as info:
            await session.ws_connect(server.url + 'ws', origin='http://example.com')
        assert info.value.status == 403
        ws = await session.ws_connect(server.url + 'ws', origin=server.url.rstrip('/'))
        await ws.close()
    run(_with_server(RecordingStation(), body))


def test_heartbeat_follows_the_page_and_commands_reach_the_station():
    station = RecordingStation()

    async def body(server, session):
        assert station.heartbeat is False                    # no page yet
        ws = await session.ws_connect(server.url + 'ws')
        await ws.send_json({'type': 'ping', 'visible': True})
        assert await _until(lambda: station.heartbeat is True)
        for _ in range(20):                 # the first state may predate the liveness check
            state = await ws.receive_json()
            if state['heartbeat']['on']:
                break
        assert state['type'] == 'state' and state['heartbeat']['on'] is True
        await ws.send_json({'type': 'drive', 'surge': 0.3, 'yaw': -0.1})
        await ws.send_json({'type': 'drive', 'surge': float('nan'), 'yaw': 0})   # dropped
        await ws.send_str('not json')                                           # dropped
        await ws.send_json({'type': 'kill'})
        await ws.send_json({'type': 'relay', 'closed': False})
        await ws.send_json({'type': 'rearm'})
        while True:
            reply = await ws.receive_json()
            if reply['type'] == 'rearm_result':
                break
        assert reply == {'type': 'rearm_result', 'ok': False,
                         'text': 'rearm refused: relay open'}
        assert ('drive', 0.3, -0.1) in station.calls
        assert not any(c[0] == 'drive' and c[1] != c[1] for c in station.calls)
        assert ('kill',) in station.calls and ('relay', False) in station.calls
        await ws.close()
        assert await _until(lambda: station.heartbeat is False)      # page closed
        assert station.calls[-1] == ('neutral',)

    run(_with_server(station, body))


def test_a_page_that_stops_pinging_stops_the_heartbeat():
    station = RecordingStation()

    async def body(server, session):
        ws = await session.ws_connect(server.url + 'ws')
        pinged = time.monotonic()
        await ws.send_json({'type': 'ping', 'visible': True})
        assert await _until(lambda: station.heartbeat is True)
        assert await _until(lambda: station.heartbeat is False, 3.0)  # socket open, silent
        # not before the ping timeout (0.3 s) counted from the last ping the server took
        assert time.monotonic() - pinged >= 0.3
        await ws.send_json({'type': 'drive', 'surge': 0.5, 'yaw': 0.0})
        await asyncio.sleep(0.1)
        assert ('drive', 0.5, 0.0) not in station.calls   # no driving without a live page
        await ws.close()

    run(_with_server(station, body, liveness=ConsoleLiveness(ping_timeout_s=0.3)))
