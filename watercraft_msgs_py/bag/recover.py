"""Recovery of a damaged or unfinished MCAP bag into a new, verified bag.

A recorder killed without closing (power loss, SIGKILL) leaves an MCAP file without its
summary and footer, which readers refuse; a flipped bit damages a chunk. ``recover_bag``
scans the file (``scan.scan_mcap``: every CRC checked, resynchronising on the next valid
chunk after a damaged one), copies every trusted message into a new bag, and reports what
was lost: the damaged regions with their time ranges and per-topic counts.
"""

from dataclasses import dataclass
from dataclasses import field
from pathlib import Path

from watercraft_msgs_py.bag.errors import BagError
from watercraft_msgs_py.bag.reader import damage_text
from watercraft_msgs_py.bag.reader import mcap_file_of
from watercraft_msgs_py.bag.scan import scan_mcap
from watercraft_msgs_py.bag.writer import BagWriter
from watercraft_msgs_py.bag.writer import FlushPolicy


@dataclass
class RecoveryResult:
    """What ``recover_bag`` copied and what it could not.

    Attributes
    ----------
    path : Path
        The new bag.
    message_count : int
        Messages copied.
    counts : dict
        Messages copied per topic.
    damage : list of scan.Damage
        Damaged or missing regions of the source (empty: it was complete and intact).
    skipped_topics : dict
        Topics whose messages could not be copied, and why.
    topics : dict
        Channel id -> topic of the source, to name the per-channel losses.
    """

    path: Path
    mcap_path: Path
    message_count: int
    counts: dict
    damage: list
    skipped_topics: dict = field(default_factory=dict)
    topics: dict = field(default_factory=dict)

    @property
    def lost_anything(self):
        """True when messages were lost (or may have been: an unfinished file), or a topic
        could not be copied; damage to an index or a header alone loses nothing."""
        return any(d.lost_messages for d in self.damage) or bool(self.skipped_topics)

    def loss_lines(self):
        """One line per damaged region: LOST (where, when, messages per topic) or DAMAGE."""
        out = []
        for d in self.damage:
            line = ('LOST: ' if d.lost_messages else 'DAMAGE (no message lost): ') + \
                f'{self.mcap_path}: {damage_text(d)}'
            if d.lost_messages and d.lost is None:
                line += ' (an unknown number of messages lost)'
            elif d.lost_messages and d.lost:
                per = ', '.join(f'{self.topics.get(c, f"channel {c}")}: {n}'
                                for c, n in sorted(d.lost.items()))
                line += f' ({d.lost_count()} messages lost: {per})'
            out.append(line)
        return out


def _qos_of(channel):
    from rosbags.rosbag2.metadata import parse_qos
    import yaml

    try:
        offered = yaml.safe_load(channel.metadata.get('offered_qos_profiles', '') or '[]')
        return parse_qos(offered or [])
    except (yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError):
        return None  # damaged QoS text cannot be verified by a CRC here: keep the messages


def recover_bag(src, out, typestore=None):
    """Copy every trusted message of a damaged or truncated MCAP bag into a new bag.

    Parameters
    ----------
    src : str or Path
        The damaged bag directory (one .mcap inside) or .mcap file.
    out : str or Path
        New bag directory to write (must not exist). Nothing is written when no complete
        message can be recovered.

    Returns
    -------
    RecoveryResult

    Raises
    ------
    BagError
        ``src`` is missing or not MCAP, ``out`` exists, or no complete message survived.
    """
    mcap = mcap_file_of(src)
    out = Path(out)
    if out.exists():
        raise BagError(f'{out} exists already; a bag is never overwritten')
    writer = None
    topics = {}  # channel id -> topic in the writer, or None when skipped
    skipped = {}

    def topic_for(channel_id, channel, schema):
        if channel_id in topics:
            return topics[channel_id]
        topics[channel_id] = None
        if channel is None:
            skipped[f'channel {channel_id}'] = 'no record of its channel survived'
        elif schema is None or channel.message_encoding != 'cdr':
            skipped[channel.topic] = f'not a CDR ROS 2 channel ({channel.message_encoding})'
        else:
            try:
                writer.add_topic(channel.topic, schema.name, qos=_qos_of(channel))
                topics[channel_id] = channel.topic
            except BagError as exc:
                skipped[channel.topic] = str(exc)
        return topics[channel_id]

    def on_message(channel_id, channel, schema, log_time, data):
        nonlocal writer
        if writer is None:
            writer = BagWriter(out, typestore=typestore,
                               policy=FlushPolicy(max_chunk_interval_s=None)).open()
        topic = topic_for(channel_id, channel, schema)
        if topic is not None:
            writer.write(topic, log_time, data)

    try:
        result = scan_mcap(mcap, on_message=on_message)
        if writer is not None:
            for channel in result.channels.values():  # topics whose messages were all lost
                topic_for(channel.id, channel, result.schemas.get(channel.schema_id))
    finally:
        if writer is not None:
            writer.close()
    names = {c.id: c.topic for c in result.channels.values()}
    if writer is None or not writer.message_count:
        if writer is not None:
            _remove_bag(out)
        why = '; '.join(RecoveryResult(out, mcap, 0, {}, result.damage, skipped,
                                       names).loss_lines()[:3]) or 'it holds no message'
        raise BagError(f'{mcap}: no complete message to recover, nothing written ({why})')
    return RecoveryResult(out, mcap, writer.message_count, dict(writer.counts), result.damage,
                          skipped, names)


def _remove_bag(path):
    for child in path.iterdir():
        child.unlink()
    path.rmdir()
