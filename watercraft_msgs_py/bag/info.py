"""Summaries of a bag (``watercraft bag info``) and its integrity check (``--check``)."""

from dataclasses import dataclass
from dataclasses import field
from pathlib import Path

from watercraft_msgs_py.bag.metadata import metadata_storage
from watercraft_msgs_py.bag.metadata import metadata_version
from watercraft_msgs_py.bag.reader import BagReader
from watercraft_msgs_py.bag.reader import damage_text
from watercraft_msgs_py.bag.reader import mcap_file_of
from watercraft_msgs_py.bag.reader import resolve_bag
from watercraft_msgs_py.bag.scan import scan_mcap


@dataclass
class TopicSummary:
    """One topic of a bag: type, message count, time span and mean rate."""

    name: str
    msgtype: str
    count: int
    first_ns: int | None = None
    last_ns: int | None = None
    serialization_format: str = 'cdr'
    qos: list = field(default_factory=list)
    type_hash: str = ''

    @property
    def rate_hz(self):
        """Mean rate (count - 1) / span, or None for fewer than two messages."""
        if self.count < 2 or self.first_ns is None or self.last_ns <= self.first_ns:
            return None
        return (self.count - 1) / ((self.last_ns - self.first_ns) * 1e-9)


@dataclass
class BagInfo:
    """Summary of a bag (``bag_info``)."""

    path: Path
    storage: str
    version: int | None
    message_count: int
    start_ns: int | None
    end_ns: int | None
    topics: list

    @property
    def duration_s(self):
        if self.start_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) * 1e-9

    @property
    def rate_hz(self):
        """Mean rate over all topics (messages per second), None if undefined."""
        if self.message_count < 2 or self.duration_s <= 0:
            return None
        return (self.message_count - 1) / self.duration_s

    @property
    def types(self):
        return {t.name: t.msgtype for t in self.topics}

    @property
    def counts(self):
        return {t.name: t.count for t in self.topics}

    def format(self):
        """Human-readable text, like ``ros2 bag info`` plus rates."""
        import datetime

        lines = [f'Bag:          {self.path}',
                 f'Storage:      {self.storage} (rosbag2 metadata version '
                 f'{self.version if self.version is not None else "none"})',
                 f'Duration:     {self.duration_s:.3f} s']
        if self.start_ns is not None:
            for label, ns in (('Start:', self.start_ns), ('End:', self.end_ns)):
                stamp = datetime.datetime.fromtimestamp(ns * 1e-9, datetime.timezone.utc)
                lines.append(f'{label:<14}{stamp.isoformat(timespec="milliseconds")} '
                             f'({ns * 1e-9:.9f})')
        rate = self.rate_hz
        lines.append(f'Messages:     {self.message_count}'
                     + (f' ({rate:.2f} msg/s)' if rate is not None else ''))
        lines.append(f'Topics:       {len(self.topics)}')
        width = max([len(t.name) for t in self.topics] + [5])
        twidth = max([len(t.msgtype) for t in self.topics] + [4])
        for t in self.topics:
            trate = t.rate_hz
            rate_text = f'{trate:9.2f} Hz' if trate is not None else '        - Hz'
            lines.append(f'  {t.name:<{width}}  {t.msgtype:<{twidth}}  {t.count:8d} msgs '
                         f'{rate_text}')
        return '\n'.join(lines)


def bag_info(path, scan=True):
    """Summarise a bag: topics, types, counts, duration and rates.

    Parameters
    ----------
    path : str or Path
        Bag directory or single ``.mcap`` file.
    scan : bool
        Read every message's timestamp to give each topic's own time span and rate (reads
        the whole file). False uses the bag's span for every topic.

    Returns
    -------
    BagInfo

    Raises
    ------
    BagError
        Missing, empty, truncated or foreign bag.
    """
    with BagReader(path) as bag:
        reader = bag.rosbags_reader
        summaries = {}
        for conn in reader.connections:
            s = summaries.get(conn.topic)
            if s is None:
                s = summaries[conn.topic] = TopicSummary(
                    conn.topic, conn.msgtype, 0,
                    serialization_format=conn.ext.serialization_format,
                    qos=list(conn.ext.offered_qos_profiles), type_hash=conn.digest)
            if not scan:
                s.count += conn.msgcount
        count = reader.message_count
        start = reader.start_time if count else None
        # rosbags reports end as last + 1 ns; the bag's span is last - first.
        end = reader.end_time - 1 if count else None
        if scan:
            count = 0
            for topic, _, timestamp, _ in bag.messages():
                s = summaries[topic]
                s.count += 1
                count += 1
                if s.first_ns is None or timestamp < s.first_ns:
                    s.first_ns = timestamp
                if s.last_ns is None or timestamp > s.last_ns:
                    s.last_ns = timestamp
        else:
            for s in summaries.values():
                if s.count:
                    s.first_ns, s.last_ns = start, end
        storage = 'mcap'
        version = None
        target = resolve_bag(path)
        if target.is_dir():
            version = metadata_version(target)
            storage = metadata_storage(target) or storage
        elif target.suffix == '.db3':
            storage = 'sqlite3'
    return BagInfo(Path(path), storage, version, count, start, end, list(summaries.values()))


# --------------------------------------------------------------------------------------
# Integrity


@dataclass
class CheckReport:
    """What ``check_bag`` found in an MCAP file: verified chunks and every damage."""

    mcap_path: Path
    scan: object  # scan.ScanResult
    topics: dict = field(default_factory=dict)  # channel id -> topic

    @property
    def ok(self):
        return self.scan.ok

    def lines(self):
        s = self.scan
        out = [f'Check:        {self.mcap_path}: {s.chunks_ok} chunks verified by CRC, '
               f'{s.messages} messages readable'
               + (f', {s.chunks_unverified} chunks without CRC (not verifiable)'
                  if s.chunks_unverified else ''),
               f'              data section CRC {s.data_crc}, summary CRC {s.summary_crc}']
        for d in s.damage:
            lost = ''
            if d.lost_messages:
                if d.lost is None:
                    lost = ' (an unknown number of messages lost)'
                else:
                    per = ', '.join(f'{self.topics.get(c, f"channel {c}")}: {n}'
                                    for c, n in sorted(d.lost.items()))
                    lost = f' ({d.lost_count()} messages lost: {per})' if per else ''
            out.append(f'  DAMAGE: {damage_text(d)}{lost}')
        if not self.ok:
            verdict = ('DAMAGED - `watercraft bag recover BAG OUT` copies every good message '
                       'into a new bag')
        elif s.chunks_unverified:
            verdict = (f'OK as far as it can be told ({s.chunks_unverified} chunks were '
                       'written without a CRC)')
        else:
            verdict = 'OK'
        out.append('Integrity:    ' + verdict)
        return out


def check_bag(path):
    """Verify every CRC and record of a bag's MCAP file (``watercraft bag info --check``).

    Returns
    -------
    CheckReport

    Raises
    ------
    BagError
        Not an MCAP bag (missing, foreign, not a regular file).
    """
    mcap = mcap_file_of(path)
    result = scan_mcap(mcap)
    return CheckReport(mcap, result, {c.id: c.topic for c in result.channels.values()})
