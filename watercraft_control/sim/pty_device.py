"""A simulated serial device on a pseudo-terminal, with a stable link name.

The device side owns the pty master; the program under test opens the slave (or the
symlink ``link``) with pyserial like any /dev/ttyUSB*.  ``unplug()`` closes the master, so
the program sees what it would see when a USB adapter is pulled (reads and writes raise
``serial.SerialException``); ``plug()`` makes a new pty behind the same link name.

Baud rate is not emulated by a pty, so ``write_paced`` sleeps as a real line
would: 10 bits per byte (8N1).
"""

import os
import select
import threading
import time
import tty


class PtyDevice:
    """One pseudo-terminal whose slave end is linked at ``link`` (optional)."""

    def __init__(self, link=None, baud=4800):
        self.link = link
        self.baud = baud
        self.master = None
        self.slave_name = None
        self._slave_fd = None
        self._lock = threading.Lock()
        self.plug()

    @property
    def port(self):
        """The name a client should open: the link if any, else the slave's tty name."""
        return self.link or self.slave_name

    @property
    def plugged(self):
        return self.master is not None

    def plug(self):
        """Create the pty (again) and point the link at it."""
        with self._lock:
            if self.master is not None:
                return
            master, slave = os.openpty()
            tty.setraw(master)
            tty.setraw(slave)
            self.master, self._slave_fd = master, slave
            self.slave_name = os.ttyname(slave)
            if self.link:
                tmp = f'{self.link}.tmp{os.getpid()}'
                if os.path.lexists(tmp):
                    os.unlink(tmp)
                os.symlink(self.slave_name, tmp)
                os.replace(tmp, self.link)  # atomic: a client never sees no link

    def unplug(self, remove_link=True):
        """Close the pty: the client's next read or write fails as on a pulled cable."""
        with self._lock:
            if self.master is None:
                return
            for fd in (self.master, self._slave_fd):
                try:
                    os.close(fd)
                except OSError:
                    pass
            self.master = self._slave_fd = None
            if self.link and remove_link and os.path.lexists(self.link):
                os.unlink(self.link)

    close = unplug

    def write(self, data):
        """Write bytes at once (no pacing); returns False when unplugged."""
        master = self.master
        if master is None:
            return False
        try:
            view = memoryview(data)
            while view:
                written = os.write(master, view)
                view = view[written:]
            return True
        except OSError:
            return False

    def write_paced(self, data, baud=None):
        """Write as a serial line at ``baud`` would (10 bits per byte, 8N1)."""
        seconds = len(data) * 10.0 / float(baud or self.baud)
        start = time.monotonic()
        ok = self.write(data)
        remaining = seconds - (time.monotonic() - start)
        if remaining > 0:
            time.sleep(remaining)
        return ok

    def read(self, timeout=0.1, max_bytes=4096):
        """Bytes the client wrote, waiting at most ``timeout`` s; b'' when none or unplugged."""
        master = self.master
        if master is None:
            time.sleep(timeout)
            return b''
        try:
            ready, _, _ = select.select([master], [], [], timeout)
            if not ready:
                return b''
            return os.read(master, max_bytes)
        except OSError:
            return b''

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.unplug()
