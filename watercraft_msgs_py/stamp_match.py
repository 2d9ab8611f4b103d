"""The inputs of one camera frame, matched by their header stamps across topics.

A stage that needs a frame and what earlier stages made of it (its horizon, its water mask)
receives them on separate topics, in either order.  Each input waits by its stamp until
every input of that stamp has come; then they are handed over together.  Inputs come in
stamp order, so a frame older than a completed one will not be completed any more: it is
dropped and counted.  No rclpy: anything with ``header.stamp.sec`` / ``.nanosec``.
"""

from collections import OrderedDict


def stamp_key(header):
    """(sec, nanosec) of a std_msgs/Header, the key inputs are matched by."""
    return (int(header.stamp.sec), int(header.stamp.nanosec))


class StampMatcher:
    """Inputs kept by stamp until every kind of one stamp has come.

    Parameters
    ----------
    limits : dict of str to int
        Per kind of input, how many wait at most (the oldest beyond are dropped).
    frame : str
        The kind whose drops are counted (a camera frame that will not be processed).

    Attributes
    ----------
    stores : dict of str to OrderedDict
        Per kind, stamp -> message, oldest first.
    """

    def __init__(self, limits, frame='frame'):
        if frame not in limits:
            raise ValueError(f'the frame kind {frame!r} is not among {sorted(limits)}')
        self.limits = dict(limits)
        self.frame = frame
        self.stores = {kind: OrderedDict() for kind in self.limits}

    def put(self, kind, msg):
        """Keep ``msg`` (of ``kind``); returns (inputs, dropped).

        ``inputs``: {kind: message} of its stamp when it completed them (they are then
        forgotten), else None.  ``dropped``: frames given up on by this call (beyond their
        limit, or older than the completed one).
        """
        key = stamp_key(msg.header)
        store = self.stores[kind]
        store[key] = msg
        dropped = 0
        while len(store) > self.limits[kind]:
            store.popitem(last=False)
            dropped += kind == self.frame
        if not all(key in waiting for waiting in self.stores.values()):
            return None, dropped
        inputs = {name: waiting.pop(key) for name, waiting in self.stores.items()}
        frames = self.stores[self.frame]
        for old in [k for k in frames if k < key]:
            del frames[old]
            dropped += 1
        return inputs, dropped
