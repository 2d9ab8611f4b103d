"""The operator console: the shore station served to a browser on this machine (aiohttp).

One page (``static/index.html``, plain HTML and JavaScript, no build step) talks to this
process over one WebSocket:

- page -> shore (JSON): ``ping`` (every 100 ms, with ``visible``), ``kill``, ``rearm``,
  ``drive`` (``surge``, ``yaw`` in [-1, 1]), ``neutral``, ``relay`` (``closed``; only when
  the station reports a shore relay);
- shore -> page: ``state`` (JSON, ``view_model.console_state``) at ``state_hz``, the
  newest picture from the boat as a binary message (JPEG) when there is a new one and
  the page has taken the previous one (latest only, never a queue), ``rearm_result``.

The console is the shore station: the shore heartbeat is sent only while a page is live
(``liveness.ConsoleLiveness``): closing the page, losing its connection or hiding it for
longer than the timeout stops the heartbeat, and the boat kills itself after its
``heartbeat_timeout_s``.

It listens on 127.0.0.1 only (the operator's own machine: nothing listens on the LAN but
the link) and refuses WebSocket connections whose ``Origin`` is another site, so a web page
in the same browser cannot drive the boat.
"""

import asyncio
import itertools
import json
import math
from pathlib import Path
import signal
import threading
import time

from aiohttp import web
from aiohttp import WSMsgType

from watercraft_control.core.link.view_stream import KIND_DIAGNOSTICS
from watercraft_control.core.link.view_stream import KIND_JPEG
from watercraft_control.shore.console.liveness import ConsoleLiveness
from watercraft_control.shore.console.view_model import console_state

STATIC = Path(__file__).resolve().parent / 'static'
DEFAULT_CONSOLE_PORT = 8080
LIVENESS_PERIOD_S = 0.05


class ConsoleServer:
    """Serve the console for ``station`` (a ShoreStation) and ``view`` (a VideoClient or None).

    Parameters
    ----------
    station : ShoreStation
        Started by the caller; the console switches its heartbeat on and off.
    view : VideoClient, optional
        The boat's picture and diagnostics.
    host, port : str, int
        Where to listen (port 0: any free port, see ``port`` after ``start``).
    liveness : ConsoleLiveness, optional
    state_hz : float
        State messages per second to each page.
    """

    def __init__(self, station, view=None, host='127.0.0.1', port=DEFAULT_CONSOLE_PORT,
                 liveness=None, state_hz=5.0, log=print):
        self.station = station
        self.view = view
        self.host = host
        self.port = int(port)
        self.liveness = liveness or ConsoleLiveness()
        self.state_period_s = 1.0 / float(state_hz)
        self.log = log
        self._ids = itertools.count(1)
        self._heartbeat_on = None
        self._heartbeat_reason = 'no console page open'
        self._loop = None
        self._runner = None
        self._thread = None
        self._started = threading.Event()
        self._stop = None
        self.kills = 0
        self.commands = 0

    # -- life cycle ----------------------------------------------------------------------
    def app(self):
        app = web.Application()
        app.router.add_get('/', self._index)
        app.router.add_get('/ws', self._websocket)
        app.router.add_static('/static/', STATIC, show_index=False)
        return app

    async def start_async(self):
        self._set_heartbeat(False, 'no console page open')
        self._runner = web.AppRunner(self.app(), access_log=None)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        self.port = self._runner.addresses[0][1]
        self._liveness_task = asyncio.ensure_future(self._liveness_loop())
        return self

    async def stop_async(self):
        self._liveness_task.cancel()
        self._set_heartbeat(False, 'console stopped')
        await self._runner.cleanup()

    def start(self):
        """Serve in a thread of its own; returns self once listening."""
        self._thread = threading.Thread(target=self._serve_thread, name='console',
                                        daemon=True)
        self._thread.start()
        if not self._started.wait(10.0):
            raise RuntimeError('the console did not start')
        if self._start_error is not None:
            raise self._start_error
        return self

    def stop(self):
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None

    def serve_forever(self):
        """Serve in this (main) thread until SIGINT or SIGTERM."""
        self._start_error = None
        asyncio.run(self._main(handle_signals=True))

    _start_error = None

    def _serve_thread(self):
        try:
            asyncio.run(self._main())
        except OSError as exc:
            self._start_error = exc
            self._started.set()

    async def _main(self, handle_signals=False):
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        if handle_signals:
            for signum in (signal.SIGINT, signal.SIGTERM):
                self._loop.add_signal_handler(signum, self._stop.set)
        await self.start_async()
        self._started.set()
        try:
            await self._stop.wait()
        finally:
            await self.stop_async()

    @property
    def url(self):
        return f'http://{self.host}:{self.port}/'

    # -- liveness ------------------------------------------------------------------------
    def _set_heartbeat(self, on, reason):
        if on != self._heartbeat_on:
            self.station.set_heartbeat(on)
            if not on:
                self.station.neutral()
            if self._heartbeat_on is not None:
                self.log(f'console: shore heartbeat {"on" if on else "OFF: " + reason}',
                         flush=True)
        self._heartbeat_on = on
        self._heartbeat_reason = reason

    def _check_liveness(self):
        on, reason = self.liveness.allowed(time.monotonic())
        self._set_heartbeat(on, reason)

    async def _liveness_loop(self):
        while True:
            self._check_liveness()
            await asyncio.sleep(LIVENESS_PERIOD_S)

    # -- HTTP ----------------------------------------------------------------------------
    async def _index(self, request):
        return web.FileResponse(STATIC / 'index.html', headers={'Cache-Control': 'no-store'})

    def _origin_ok(self, request):
        origin = request.headers.get('Origin')
        if origin is None:
            return True          # not a browser: a local program, which could do more anyway
        return origin.rstrip('/') in (f'http://{request.host}', f'https://{request.host}')

    async def _websocket(self, request):
        if not self._origin_ok(request):
            raise web.HTTPForbidden(text='cross-site WebSocket refused')
        ws = web.WebSocketResponse(heartbeat=None, max_msg_size=1 << 16)
        await ws.prepare(request)
        page_id = next(self._ids)
        self.liveness.ping(page_id, time.monotonic(), visible=True)
        sender = asyncio.ensure_future(self._send_loop(ws))
        try:
            async for msg in ws:
                if msg.type != WSMsgType.TEXT:
                    continue
                await self._on_message(ws, page_id, msg.data)
        finally:
            sender.cancel()
            self.liveness.close(page_id)
            self._check_liveness()
        return ws

    async def _on_message(self, ws, page_id, text):
        try:
            message = json.loads(text)
            kind = message['type']
        except (ValueError, KeyError, TypeError):
            return
        now = time.monotonic()
        if kind == 'ping':
            self.liveness.ping(page_id, now, visible=bool(message.get('visible', True)))
            if not message.get('visible', True):
                self._check_liveness()
        elif kind == 'kill':
            self.kills += 1
            self.station.kill()
        elif kind == 'neutral':
            self.station.neutral()
        elif kind == 'relay':
            # only a station that reports a shore relay has one to open (a software relay
            # when the shore has no physical one: open = killed, and re-arm blocked)
            if self.station.state().relay_closed is not None:
                self.station.set_relay(bool(message.get('closed')))
        elif kind == 'drive':
            surge, yaw = message.get('surge'), message.get('yaw')
            if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in (surge, yaw)):
                return
            if self._heartbeat_on:
                self.commands += 1
                self.station.drive(surge, yaw)
        elif kind == 'rearm':
            loop = asyncio.get_running_loop()
            ok, text = await loop.run_in_executor(None, self.station.rearm)
            await ws.send_json({'type': 'rearm_result', 'ok': bool(ok), 'text': str(text)})

    async def _send_loop(self, ws):
        last_seq = None
        next_state = 0.0
        while not ws.closed:
            now = time.monotonic()
            frame = self.view.latest(KIND_JPEG) if self.view is not None else None
            if frame is not None and frame.seq != last_seq:
                last_seq = frame.seq
                await ws.send_bytes(frame.data)
            if now >= next_state:
                next_state = now + self.state_period_s
                await ws.send_str(json.dumps(self._state(now)))
            await asyncio.sleep(0.02)

    def _state(self, now):
        image = self.view.latest(KIND_JPEG) if self.view is not None else None
        diag = self.view.latest(KIND_DIAGNOSTICS) if self.view is not None else None
        statuses = []
        if diag is not None:
            try:
                statuses = json.loads(diag.data.decode('utf-8')).get('statuses', [])
            except (ValueError, UnicodeDecodeError):
                statuses = []
        return console_state(
            self.station.state(), bool(self._heartbeat_on), self._heartbeat_reason,
            None if image is None else now - image.received_s,
            self.view.frames if self.view is not None else 0,
            statuses, None if diag is None else now - diag.received_s,
            self.liveness.pages())
