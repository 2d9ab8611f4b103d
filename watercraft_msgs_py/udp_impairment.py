"""A UDP relay that loses, delays and jitters datagrams both ways, as ``tc netem`` would.

For kernels built without ``sch_netem`` (``CONFIG_NET_SCH_NETEM`` not set): the sender
talks to the relay's ``listen`` address, the relay forwards to ``target`` from a socket of
its own and sends the answers back to the last sender.  Each datagram is lost with
probability ``loss``, else delivered after a normal delay (mean ``delay_s``, deviation
``jitter_s``, clipped at 0), in order: a datagram never overtakes the one before it in
the same direction (a single radio or cable link is a queue; netem's jitter reorders
unless told otherwise, and MAVLink signing refuses a frame older than the last one of
its stream, so reordering would read as replays).  Sockets are opened in ``start()``:
open them inside a network namespace to put the relay there.
"""

import heapq
import random
import select
import socket
import threading
import time


class UdpImpairment:
    """See the module docstring.

    Parameters
    ----------
    listen : (str, int)
        Address the sender talks to (port 0: any; see ``address`` after ``start``).
    target : (str, int)
        Where datagrams are forwarded.
    loss : float
        Loss probability per datagram and direction (0..1).
    delay_s, jitter_s : float
        Mean and standard deviation of the one-way delay.
    seed : int, optional
    """

    def __init__(self, listen, target, loss=0.0, delay_s=0.0, jitter_s=0.0, seed=None):
        if not 0.0 <= loss < 1.0 or delay_s < 0 or jitter_s < 0:
            raise ValueError('loss in [0, 1), delay and jitter >= 0')
        self.listen, self.target = listen, target
        self.loss, self.delay_s, self.jitter_s = float(loss), float(delay_s), float(jitter_s)
        self.random = random.Random(seed)
        self.received = self.forwarded = self.dropped = 0
        self._queue = []
        self._cond = threading.Condition()
        self._running = False
        self._threads = []
        self._client = None
        self._seq = 0
        self._last_due = {}             # per direction: delivery time of the last datagram

    def start(self):
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(self.listen)
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind((self.listen[0], 0))
        self.address = self.front.getsockname()
        self._running = True
        for target, name in ((self._receive, 'impairment-rx'), (self._deliver, 'impairment-tx')):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)
        return self

    def stop(self):
        self._running = False
        with self._cond:
            self._cond.notify_all()
        for thread in self._threads:
            thread.join(2.0)
        self.front.close()
        self.back.close()

    def _schedule(self, data, sock, address):
        self.received += 1
        if self.random.random() < self.loss:
            self.dropped += 1
            return
        delay = max(0.0, self.random.gauss(self.delay_s, self.jitter_s)) if self.jitter_s \
            else self.delay_s
        with self._cond:
            self._seq += 1
            due = max(time.monotonic() + delay, self._last_due.get(id(sock), 0.0))
            self._last_due[id(sock)] = due
            heapq.heappush(self._queue, (due, self._seq, data, sock, address))
            self._cond.notify()

    def _receive(self):
        while self._running:
            try:
                ready, _, _ = select.select([self.front, self.back], [], [], 0.1)
            except (OSError, ValueError):
                return
            for sock in ready:
                try:
                    data, sender = sock.recvfrom(65535)
                except OSError:
                    continue
                if sock is self.front:
                    self._client = sender
                    self._schedule(data, self.back, self.target)
                elif self._client is not None:
                    self._schedule(data, self.front, self._client)

    def _deliver(self):
        while self._running:
            with self._cond:
                while self._running and (not self._queue
                                         or self._queue[0][0] > time.monotonic()):
                    wait = self._queue[0][0] - time.monotonic() if self._queue else 0.1
                    self._cond.wait(max(0.0, min(wait, 0.1)))
                if not self._running:
                    return
                _, _, data, sock, address = heapq.heappop(self._queue)
            try:
                sock.sendto(data, address)
                self.forwarded += 1
            except OSError:
                self.dropped += 1      # the link is down (cut): lost like on a wire
