"""Two hosts on one machine: a pair of network namespaces joined by a veth link (root only).

``NetnsPair`` makes two namespaces (say ``boat`` and ``shore``), a veth pair with one end in
each, IPv4 addresses and a multicast route on both ends, and removes them again.  ``netem``
shapes the link (loss, delay, jitter) with ``tc``; ``cut`` and ``restore`` take the link
down and up as a pulled cable would (``ip link set ... down``).  Processes run in a
namespace with ``popen``; ``enter`` switches the calling thread into one (sockets opened
then belong to it), so a test can put a shore station on the far end of the link.
Nothing is sent outside the two namespaces.
"""

import contextlib
import ctypes
import os
import shutil
import subprocess
import uuid

CLONE_NEWNET = 0x40000000


def netns_unavailable_reason():
    """Why two-namespace tests cannot run here ('' when they can)."""
    if os.geteuid() != 0:
        return 'needs root (ip netns, veth, tc netem)'
    for tool in ('ip', 'tc'):
        if shutil.which(tool) is None:
            return f'{tool} (iproute2) is not installed'
    name = f'wcprobe{uuid.uuid4().hex[:8]}'
    probe = subprocess.run(['ip', 'netns', 'add', name], capture_output=True, text=True)
    if probe.returncode != 0:
        return f'ip netns add failed: {probe.stderr.strip()}'
    subprocess.run(['ip', 'netns', 'del', name], capture_output=True)
    return ''


class NetemUnavailable(RuntimeError):
    """This kernel has no netem queueing discipline (CONFIG_NET_SCH_NETEM not set)."""


def _run(*args):
    result = subprocess.run(list(args), capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f'{" ".join(args)}: {result.stderr.strip()}')
    return result.stdout


class NetnsPair:
    """Namespaces ``boat`` and ``shore`` (unique names) joined by a veth pair.

    Parameters
    ----------
    boat_address, shore_address : str
        The two ends' IPv4 addresses (a /24 between them).
    """

    def __init__(self, boat_address='10.77.0.1', shore_address='10.77.0.2'):
        tag = uuid.uuid4().hex[:6]
        self.boat = f'wcboat{tag}'
        self.shore = f'wcshore{tag}'
        self.interfaces = {self.boat: f'wcb{tag}', self.shore: f'wcs{tag}'}
        self.addresses = {self.boat: boat_address, self.shore: shore_address}
        self.boat_address = boat_address
        self.shore_address = shore_address
        self._created = []

    def __enter__(self):
        try:
            self.create()
        except BaseException:
            self.destroy()
            raise
        return self

    def __exit__(self, *exc):
        self.destroy()

    def create(self):
        for ns in (self.boat, self.shore):
            _run('ip', 'netns', 'add', ns)
            self._created.append(ns)
            _run('ip', '-n', ns, 'link', 'set', 'lo', 'up')
        b, s = self.interfaces[self.boat], self.interfaces[self.shore]
        _run('ip', 'link', 'add', b, 'netns', self.boat, 'type', 'veth', 'peer', 'name', s,
             'netns', self.shore)
        for ns in (self.boat, self.shore):
            dev = self.interfaces[ns]
            _run('ip', '-n', ns, 'addr', 'add', f'{self.addresses[ns]}/24', 'dev', dev)
            _run('ip', '-n', ns, 'link', 'set', dev, 'up')
            _run('ip', '-n', ns, 'route', 'replace', '224.0.0.0/4', 'dev', dev)
        return self

    def destroy(self):
        for ns in reversed(self._created):
            subprocess.run(['ip', 'netns', 'del', ns], capture_output=True)
        self._created = []

    # -- the link ------------------------------------------------------------------------
    def netem(self, loss_pct=0.0, delay_ms=0.0, jitter_ms=0.0):
        """Shape both directions: each end's egress loses and delays (normal jitter).

        Raises
        ------
        NetemUnavailable
            The kernel has no netem (then ``udp_impairment.UdpImpairment`` can stand in).
        """
        for ns in (self.boat, self.shore):
            args = ['tc', '-n', ns, 'qdisc', 'replace', 'dev', self.interfaces[ns], 'root',
                    'netem']
            if delay_ms:
                args += ['delay', f'{delay_ms}ms']
                if jitter_ms:
                    args += [f'{jitter_ms}ms', 'distribution', 'normal']
            if loss_pct:
                args += ['loss', f'{loss_pct}%']
            try:
                _run(*args)
            except RuntimeError as exc:
                if 'unknown' in str(exc).lower():
                    raise NetemUnavailable(f'no tc netem on this kernel: {exc}') from None
                raise

    def cut(self):
        """Take the link down on the boat's end, as a pulled cable."""
        _run('ip', '-n', self.boat, 'link', 'set', self.interfaces[self.boat], 'down')

    def restore(self):
        dev = self.interfaces[self.boat]
        _run('ip', '-n', self.boat, 'link', 'set', dev, 'up')
        _run('ip', '-n', self.boat, 'route', 'replace', '224.0.0.0/4', 'dev', dev)

    # -- processes and threads -----------------------------------------------------------
    def command(self, ns, argv):
        return ['ip', 'netns', 'exec', ns] + [str(a) for a in argv]

    def popen(self, ns, argv, **kwargs):
        """``subprocess.Popen`` of ``argv`` inside namespace ``ns``."""
        return subprocess.Popen(self.command(ns, argv), **kwargs)

    @contextlib.contextmanager
    def enter(self, ns):
        """Run the calling thread inside ``ns`` for the ``with`` block (then back)."""
        libc = ctypes.CDLL(None, use_errno=True)
        own = os.open('/proc/thread-self/ns/net', os.O_RDONLY)
        target = os.open(f'/run/netns/{ns}', os.O_RDONLY)
        try:
            if libc.setns(target, CLONE_NEWNET) != 0:
                raise OSError(ctypes.get_errno(), f'setns into {ns} failed')
            try:
                yield
            finally:
                if libc.setns(own, CLONE_NEWNET) != 0:
                    raise OSError(ctypes.get_errno(), 'setns back failed')
        finally:
            os.close(target)
            os.close(own)
