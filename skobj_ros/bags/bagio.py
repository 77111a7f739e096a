"""
Recorded bags: open, list, read and write rosbag2 folders and bare MCAP files.

Everything goes through the pure-Python ``rosbags`` library, so the same
files that ``ros2 bag`` reads and writes work on machines without
rosbag2_py.  A bag is a rosbag2 folder (``metadata.yaml`` plus ``.db3`` or
``.mcap`` files) or a single ``.mcap`` / ``.db3`` file, such as Foxglove and
the ``mcap`` tools write.

Messages are decoded by their type name and the field layout the bag itself
carries (the MCAP schema or rosbag2's stored message definition); only when a
bag carries no definition is ROS 2 Jazzy's layout for that type name used.
A bag written by another tool or another ROS distribution therefore decodes
the way its writer meant, ROS 1 style names (``sensor_msgs/PointCloud2``)
included, and the decoded objects have the attributes that
:mod:`skobj_ros.messages.clouds` reads.

Failures are :class:`BagError` with one line naming the path and the
problem (missing, not a bag, corrupt or truncated, wrong type for a role, no
skeleton topic), never a rosbags, sqlite or struct traceback.  No ROS
import: the offline tools run without DDS.

Recordings survive their writer's death
---------------------------------------
:class:`BagWriter` writes a recording in chunks of at most ``chunk_sec``
(:data:`CHUNK_SEC`) seconds and syncs each to disk (``fsync``): an MCAP
chunk is closed and flushed, a sqlite3 transaction committed.  A single
``.mcap`` file lies at its target path from the start.  When the writer is
killed (``kill -9``) or the machine loses power, the MCAP file has no
summary and no footer, and a rosbag2 folder no ``metadata.yaml``; the
:class:`Bag` reader then reads every complete chunk before the cut
(:class:`_CutOffMcapReader`) and says so in :attr:`Bag.recovered`, which
``replay``, ``infer-bag`` and ``make-dataset`` print.  At most the last
chunk is lost, as rosbag2 promises.
"""

from dataclasses import dataclass
import os
from pathlib import Path
import shutil
import time

from rosbags.interfaces import (MessageDefinitionFormat, Qos, QosDurability, QosHistory,
                                QosLiveliness, QosReliability, QosTime)
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer
from rosbags.rosbag2.errors import ReaderError
from rosbags.rosbag2.storage_mcap import McapReader
from rosbags.typesys import get_types_from_idl, get_types_from_msg, get_typestore, Stores
from skobj_ros.bags.locate import BagError, resolve_bag_path  # noqa: F401 - re-exported
from skobj_ros.errors import one_line
from skobj_ros.messages.qos import DEFAULT_QOS, member, QosSpec, spec_of

#: Bag seconds by which ``replay --clock`` publishes messages ahead of its clock (the
#: replayer and ``infer-bag`` must agree on it to cut the same windows).
CLOCK_LAG_SEC = 0.02

POINTCLOUD2 = 'sensor_msgs/msg/PointCloud2'
STRING = 'std_msgs/msg/String'
CLOCK = 'rosgraph_msgs/msg/Clock'

#: Role -> (message type, topic-name suffix that picks it by default, fields it must have).
ROLES = {
    'skeletons': (POINTCLOUD2, 'skeletons',
                  ('header', 'height', 'width', 'fields', 'is_bigendian', 'point_step',
                   'row_step', 'data')),
    'objects': (POINTCLOUD2, 'objects',
                ('header', 'height', 'width', 'fields', 'is_bigendian', 'point_step',
                 'row_step', 'data')),
    'ground_truth': (STRING, 'ground_truth', ('data',)),
}

STORAGES = ('mcap', 'sqlite3')

#: Seconds of recording a writer holds before it writes and syncs them to disk: what a
#: ``kill -9`` or a power loss can cost at most (``record --chunk-sec``).
CHUNK_SEC = 0.5

_SEPARATOR = '=' * 80 + '\n'


@dataclass(frozen=True)
class Topic:
    """One topic of a bag: name, normalized message type, count, offered QoS profiles."""

    name: str
    msgtype: str
    count: int
    qos: tuple
    has_definition: bool


@dataclass(frozen=True)
class Message:
    """One raw message: topic, log time (ns since the epoch) and CDR bytes."""

    topic: str
    log_ns: int
    raw: bytes


@dataclass(frozen=True)
class Roles:
    """The topics a bag provides for each recognizer role (None = absent)."""

    skeletons: str
    objects: str = None
    ground_truth: str = None


def normalize_type(name):
    """Return a type name in ROS 2 form: ``pkg/Type`` (ROS 1 style) becomes ``pkg/msg/Type``."""
    name = str(name).strip()
    parts = name.split('/')
    if len(parts) == 2 and all(parts):
        return f'{parts[0]}/msg/{parts[1]}'
    return name


_JAZZY = None


def jazzy_typestore():
    """Return the shared ROS 2 Jazzy typestore (built once: it takes a few ms)."""
    global _JAZZY
    if _JAZZY is None:
        _JAZZY = get_typestore(Stores.ROS2_JAZZY)
    return _JAZZY


def rosbags_qos(spec):
    """Return a QosSpec as the rosbags Qos written into metadata (durations unset)."""
    zero = QosTime(0, 0)
    return Qos(
        history=member(QosHistory, spec, 'history'), depth=int(spec.depth),
        reliability=member(QosReliability, spec, 'reliability'),
        durability=member(QosDurability, spec, 'durability'),
        deadline=zero, lifespan=zero, liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=zero, avoid_ros_namespace_conventions=False)


def playback_qos(topic):
    """
    Return the QoS a replay publishes ``topic`` with.

    It is the recorded publishers' QoS when they agree.  When they disagree
    a reliable publisher is used (it reaches reliable and best-effort
    subscribers alike) and transient-local only if every publisher was.  The
    depth is at least 100, because DDS discovery does not carry the
    publishers' depth (bags usually record 0) and a replay sends bursts.
    """
    if not topic.qos:
        return DEFAULT_QOS
    reliability = {q.reliability for q in topic.qos}
    durability = {q.durability for q in topic.qos}
    return QosSpec(
        reliability=reliability.pop() if len(reliability) == 1 else 'reliable',
        durability='transient_local' if durability == {'transient_local'} else 'volatile',
        history='keep_last',
        depth=max([100] + [q.depth for q in topic.qos]))


def _types_of_definition(msgdef, typename):
    """Parse a bag's message definition (ros2msg or ros2idl text) into rosbags type trees."""
    if msgdef.format == MessageDefinitionFormat.MSG:
        return get_types_from_msg(msgdef.data, typename)
    types = {}
    if msgdef.data.startswith(f'{_SEPARATOR}IDL: '):
        for part in msgdef.data.split(_SEPARATOR)[1:]:
            types.update(get_types_from_idl(part.split('\n', 1)[1]))
    else:
        types.update(get_types_from_idl(msgdef.data))
    return types


#: MCAP opcodes (the MCAP specification): a file's records are opcode, uint64 length, body.
_MCAP_OPS = range(0x01, 0x10)
_MCAP_FOOTER, _MCAP_DATA_END = 0x02, 0x0F


class _CutOffMcapReader(McapReader):
    """
    rosbags' MCAP reader, which also reads a file whose writer never closed it.

    Such a file ends without summary and footer, possibly inside a record.
    Its complete records before the cut are scanned as an unindexed MCAP
    file (schemas, channels and chunks in file order, what rosbags does for
    a file without summary) and :attr:`recovered` says what was kept:
    ``(bytes kept, bytes dropped, chunks)``; it is None for a closed file.
    """

    recovered = None

    def _open(self):
        try:
            super()._open()
            return
        except ReaderError as exc:
            if 'end magic' not in str(exc) or not self.data_start:
                raise
        self.recovered = self._recover()

    def _recover(self):
        bio = self.bio
        size = bio.seek(0, 2)
        pos = self.data_start
        while pos + 9 <= size:
            bio.seek(pos)
            op = bio.read(1)[0]
            length = int.from_bytes(bio.read(8), 'little')
            if op not in _MCAP_OPS or op in (_MCAP_FOOTER, _MCAP_DATA_END) \
                    or pos + 9 + length > size:
                break  # the cut (or zeros a power loss left after the last sync)
            pos += 9 + length
        self.data_end = pos
        self.meta_scan()
        stats = self.statistics
        if not stats.message_count:
            raise ReaderError('cut off before its first complete chunk')
        self.connections = [c._replace(msgcount=stats.channel_message_counts.get(c.id, 0))
                            for c in self.connections]
        self.metadata = self.metadata._replace(
            duration=stats.end_time - stats.start_time + 1, start_time=stats.start_time,
            end_time=stats.end_time + 1, message_count=stats.message_count)
        return pos, size - pos, stats.chunk_count


class _Reader(Reader):
    """rosbags' reader with :class:`_CutOffMcapReader` for single MCAP files."""

    STORAGE_PLUGINS = {**Reader.STORAGE_PLUGINS, '.mcap': _CutOffMcapReader}


class Bag:
    """
    An open bag: its topics, and its messages in log-time order, raw or decoded.

    Use as a context manager, or call :meth:`close`.  Iterating twice reads
    the file twice (a replay loop does), without keeping messages in memory.
    :attr:`recovered` is one line when the bag is a recording cut off by its
    writer's death (read up to its last complete chunk), else None.
    """

    def __init__(self, path):
        self.path = Path(path)
        target = resolve_bag_path(self.path)
        try:
            self._reader = _Reader(target)
            self._reader.open()
        except BagError:
            raise
        except Exception as exc:  # noqa: BLE001 - rosbags, apsw and OS errors alike
            if 'first complete chunk' in str(exc):
                raise BagError(f'{self.path}: truncated MCAP file: its writer stopped before '
                               'the first chunk was complete (nothing to recover)') from None
            if 'Profile is not ros2' in str(exc):
                raise BagError(f'{self.path}: not a ROS 2 MCAP file (its profile is not '
                               '"ros2"; ROS 1 recordings are not supported)') from None
            raise BagError(f'{self.path}: corrupt or truncated bag ({one_line(exc)})') from None
        self.storage = 'sqlite3' if target.suffix == '.db3' else (
            'mcap' if target.suffix == '.mcap' else self._folder_storage(target))
        self._connections = {}
        topics = {}
        try:
            connections = list(self._reader.connections)
        except Exception as exc:  # noqa: BLE001
            self.close()
            raise BagError(f'{self.path}: corrupt bag metadata ({one_line(exc)})') from None
        for conn in connections:
            self._connections.setdefault(conn.topic, []).append(conn)
        for name, conns in sorted(self._connections.items()):
            first = conns[0]
            qos = tuple(spec_of(q) for c in conns
                        for q in getattr(c.ext, 'offered_qos_profiles', []) or [])
            topics[name] = Topic(
                name=name, msgtype=normalize_type(first.msgtype),
                count=sum(int(c.msgcount) for c in conns), qos=qos,
                has_definition=any(c.msgdef.format != MessageDefinitionFormat.NONE
                                   and c.msgdef.data.strip() for c in conns))
        self.topics = topics
        self._decoders = {}
        self.recovered = self._recovery_note(target)

    def _recovery_note(self, target):
        """Return the line saying this bag is a recording cut off by its writer, or None."""
        cut = getattr(self._reader.storage, 'recovered', None)
        if cut is None and (target == self.path or target.suffix == '.mcap'):
            return None  # closed; a lone complete .mcap in a folder is a foreign file
        n = len(self.topics)
        what = f'{self.message_count} messages on {n} topic{"s" if n != 1 else ""}'
        if cut is not None:
            kept, dropped, chunks = cut
            tail = f'; an incomplete record of {dropped} bytes at its end skipped' if dropped \
                else ''
            return (f'{self.path}: recovered a recording cut off before its writer closed it '
                    f'(killed or power lost): {what} in {chunks} complete chunks{tail}')
        return (f'{self.path}: recovered a recording cut off before its writer closed it '
                f'(no metadata.yaml: killed or power lost): {what} read from {target.name}')

    @staticmethod
    def _folder_storage(target):
        files = list(target.glob('*.mcap'))
        return 'mcap' if files else 'sqlite3'

    # -- metadata ------------------------------------------------------------------------------
    @property
    def message_count(self):
        """Return the number of messages over all topics."""
        return sum(t.count for t in self.topics.values())

    @property
    def start_ns(self):
        """Return the log time of the first message (ns), or None for an empty bag."""
        return self._reader.start_time if self.message_count else None

    @property
    def end_ns(self):
        """Return the log time of the last message (ns), or None for an empty bag."""
        return self._reader.end_time - 1 if self.message_count else None

    def close(self):
        """Release the files."""
        reader, self._reader = getattr(self, '_reader', None), None
        if reader is not None and reader.is_open:
            reader.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # -- messages --------------------------------------------------------------------------------
    def messages(self, topics=None):
        """
        Yield :class:`Message` in log-time order, for ``topics`` (names) or all.

        A split rosbag2 folder is read file after file; rosbag2 splits by time,
        so the order holds.  Damage found while reading raises BagError naming
        how many messages were read before it.
        """
        if topics is not None:
            unknown = [t for t in topics if t not in self._connections]
            if unknown:
                raise BagError(f'{self.path}: no topic {unknown[0]!r} in this bag '
                               f'(topics: {", ".join(self.topics) or "none"})')
            conns = [c for t in topics for c in self._connections[t]]
            if not conns:
                return
        else:
            conns = ()
        count = 0
        it = iter(self._reader.messages(connections=conns))
        while True:
            try:
                conn, log_ns, raw = next(it)
            except StopIteration:
                return
            except Exception as exc:  # noqa: BLE001 - rosbags, apsw, zstd, lz4 errors alike
                raise BagError(f'{self.path}: corrupt or truncated data after {count} '
                               f'messages ({one_line(exc)})') from None
            count += 1
            yield Message(conn.topic, int(log_ns), bytes(raw))

    def decode(self, message):
        """Return the decoded message (attribute access, arrays as numpy) of a Message."""
        decoder = self._decoders.get(message.topic)
        if decoder is None:
            decoder = self._decoders[message.topic] = self._make_decoder(message.topic)
        store, typename = decoder
        try:
            return store.deserialize_cdr(message.raw, typename)
        except Exception as exc:  # noqa: BLE001 - SerdeError, struct.error, ...
            raise BagError(f'{self.path}: corrupt message on {message.topic} at log time '
                           f'{message.log_ns * 1e-9:.9f}: not a valid {typename} '
                           f'({one_line(exc)})') from None

    def decoded(self, topics=None):
        """Yield ``(Message, decoded message)`` in log-time order."""
        for message in self.messages(topics):
            yield message, self.decode(message)

    def typestore(self, topic):
        """Return ``(typestore, type name)`` decoding ``topic``: the bag's layout, else Jazzy's."""
        decoder = self._decoders.get(topic)
        if decoder is None:
            decoder = self._decoders[topic] = self._make_decoder(topic)
        return decoder

    def layout_is_jazzy(self, topic):
        """Return whether ``topic``'s layout equals ROS 2 Jazzy's for its type name."""
        store, typename = self.typestore(topic)
        jazzy = jazzy_typestore()
        if store is jazzy:
            return True
        if typename not in jazzy.fielddefs:
            return False
        # RIHS01 is ROS 2's hash of a type's full description (nested types included).
        return store.hash_rihs01(typename) == jazzy.hash_rihs01(typename)

    def _make_decoder(self, topic):
        if topic not in self._connections:
            raise BagError(f'{self.path}: no topic {topic!r} in this bag')
        info = self.topics[topic]
        typename = info.msgtype
        for conn in self._connections[topic]:
            encoding = getattr(conn.ext, 'serialization_format', 'cdr')
            if encoding != 'cdr':
                raise BagError(f'{self.path}: topic {topic} is stored as {encoding!r}, '
                               'not CDR; it cannot be decoded')
            if conn.msgdef.format == MessageDefinitionFormat.NONE or not conn.msgdef.data.strip():
                continue
            try:
                types = _types_of_definition(conn.msgdef, typename)
                store = get_typestore(Stores.EMPTY)
                store.register(types)
            except Exception as exc:  # noqa: BLE001 - TypesysError and parser errors
                raise BagError(f"{self.path}: topic {topic}: the bag's definition of "
                               f'{typename} cannot be parsed ({one_line(exc)})') from None
            if typename in store.fielddefs:
                return store, typename
        jazzy = jazzy_typestore()
        if typename in jazzy.fielddefs:
            return jazzy, typename
        raise BagError(f'{self.path}: topic {topic}: type {typename} is not a ROS 2 Jazzy '
                       'type and the bag carries no definition of it')

    def check_role(self, role, topic):
        """Raise BagError unless ``topic`` has the message type and fields ``role`` needs."""
        want, _, needed = ROLES[role]
        info = self.topics.get(topic)
        if info is None:
            raise BagError(f'{self.path}: no topic {topic!r} for the {role} role '
                           f'(topics: {", ".join(self.topics) or "none"})')
        if info.msgtype != want:
            raise BagError(f'{self.path}: topic {topic} is {info.msgtype}, but the {role} '
                           f'role needs {want}')
        store, typename = self.typestore(topic)
        names = {name for name, _ in store.fielddefs[typename][1]}
        missing = [f for f in needed if f not in names]
        if missing:
            raise BagError(f"{self.path}: topic {topic}: the bag's {typename} has no "
                           f'field {missing[0]!r}; the {role} role cannot use it')

    def pick_roles(self, skeletons=None, objects=None, ground_truth=None):
        """
        Return the topics for each role, checked: given names, else the ones named by suffix.

        By default the skeleton topic is the one topic whose name ends in
        ``skeletons`` (likewise ``objects`` and ``ground_truth``).  Objects
        and ground truth may be absent; a bag without a skeleton topic cannot
        be recognized at all and raises.
        """
        chosen = {}
        for role, given in (('skeletons', skeletons), ('objects', objects),
                            ('ground_truth', ground_truth)):
            if given:
                self.check_role(role, given)
                chosen[role] = given
                continue
            suffix = ROLES[role][1]
            found = [t for t in self.topics if t.rstrip('/').endswith(suffix)]
            if len(found) > 1:
                raise BagError(f'{self.path}: several {role} topics ({", ".join(found)}): '
                               f'choose one with --{role.replace("_", "-")} TOPIC')
            if found:
                self.check_role(role, found[0])
                chosen[role] = found[0]
            elif role == 'skeletons':
                raise BagError(f'{self.path}: no skeleton topic: no topic name ends in '
                               f'"skeletons" (topics: {", ".join(self.topics) or "none"}); '
                               'name one with --skeletons TOPIC')
        return Roles(**chosen)


def _sync_dir(path):
    """Sync a folder to disk (fsync), so that a file just made in it survives a power loss."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems cannot sync a folder; the file itself is synced
    finally:
        os.close(fd)


def open_bag(path):
    """Open a bag (rosbag2 folder, .mcap or .db3 file); raise BagError if it cannot be read."""
    return Bag(path)


class BagWriter:
    """
    Write a rosbag2 bag (``mcap`` or ``sqlite3``) or, for a path ending in ``.mcap``, one file.

    Topics need a type known to the ROS 2 Jazzy typestore: its definition and
    hash go into the bag, so any reader can decode it.  Messages are written
    in chunks: once the oldest message not yet on disk is ``chunk_sec``
    seconds old (``clock``, checked on each :meth:`write` and on
    :meth:`sync_due`, which a recorder calls while idle), the chunk is
    written and synced to disk (see the module's docstring).  :meth:`close`
    writes the index and metadata; a writer killed before it leaves a
    recording :class:`Bag` reads up to its last chunk.
    """

    def __init__(self, path, storage='mcap', compress=False, chunk_sec=CHUNK_SEC,
                 clock=time.monotonic):
        if storage not in STORAGES:
            raise BagError(f'storage {storage!r}: must be one of {STORAGES}')
        if not chunk_sec > 0:
            raise BagError(f'chunk_sec {chunk_sec!r}: must be > 0 seconds')
        self.path = Path(path)
        self.storage = storage
        self.bare = self.path.suffix == '.mcap'
        if self.bare and storage != 'mcap':
            raise BagError(f'{self.path}: a single-file bag ending in .mcap needs storage mcap')
        if self.path.exists():
            raise BagError(f'{self.path} exists already; not overwriting it')
        self._dir = (self.path.with_name(f'.{self.path.name}.part') if self.bare
                     else self.path)
        if self._dir.exists():
            shutil.rmtree(self._dir)
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        self._writer = Writer(self._dir, version=9, storage_plugin=plugin)
        if compress and storage == 'mcap':
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        try:
            self._writer.open()
            if self.bare:
                # rosbags writes a folder; its one open file moves to the target at once, so
                # the recording lies at its path from its first chunk on.  The folder is made
                # again for the metadata.yaml rosbags writes at close (then dropped).
                os.replace(self._writer.storage.path, self.path)
                self._dir.rmdir()
            else:
                _sync_dir(self.path)
            _sync_dir(self.path.parent)
        except Exception as exc:  # noqa: BLE001
            raise BagError(f'{self.path}: cannot create the bag ({one_line(exc)})') from None
        self.chunk_sec = float(chunk_sec)
        self._clock = clock
        self._pending_since = None
        self._connections = {}
        self.counts = {}
        self.synced = 0  # messages written and synced to disk
        self.closed = False

    def add_topic(self, name, msgtype, qos=()):
        """Declare a topic; ``qos`` is a sequence of QosSpec (the offered profiles)."""
        msgtype = normalize_type(msgtype)
        if name in self._connections:
            raise BagError(f'{self.path}: topic {name} added twice')
        store = jazzy_typestore()
        if msgtype not in store.fielddefs:
            raise BagError(f'cannot record {name}: {msgtype} is not a ROS 2 Jazzy type')
        self._connections[name] = self._writer.add_connection(
            name, msgtype, typestore=store,
            offered_qos_profiles=[rosbags_qos(q) for q in qos])
        self.counts[name] = 0

    def write(self, topic, log_ns, raw):
        """Append one serialized (CDR) message logged at ``log_ns`` nanoseconds."""
        self._writer.write(self._connections[topic], int(log_ns), raw)
        self.counts[topic] += 1
        if self._pending_since is None:
            self._pending_since = self._clock()
        else:
            self.sync_due()

    def sync_due(self):
        """Write and sync the pending chunk if its oldest message is ``chunk_sec`` old."""
        if self._pending_since is not None \
                and self._clock() - self._pending_since >= self.chunk_sec:
            self.sync()

    def sync(self):
        """
        Write the messages not yet on disk as one chunk and sync it (fsync / commit).

        The storage objects are rosbags' (pinned in requirements.txt): the
        MCAP writer's pending chunk and file, the sqlite3 writer's connection.
        """
        storage = self._writer.storage
        if self.storage == 'mcap':
            if storage.chunk.msgs:
                storage.close_chunk()
            storage.bio.flush()
            os.fsync(storage.bio.fileno())
        else:
            storage.conn.commit()
        self._pending_since = None
        self.synced = sum(self.counts.values())

    def close(self):
        """Write index and metadata (a single .mcap: summary and footer at its path)."""
        if self.closed:
            return
        self.closed = True
        if self.bare:
            self._dir.mkdir()
        self._writer.close()
        if self.bare:
            shutil.rmtree(self._dir)
            with open(self.path, 'rb+') as f:
                os.fsync(f.fileno())
        self.synced = sum(self.counts.values())

    def abort(self):
        """Drop everything written (the bag is not created)."""
        if self.closed:
            return
        self.closed = True
        self._writer.abort()
        if self.bare:
            self.path.unlink(missing_ok=True)
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        if exc_type is None or issubclass(exc_type, KeyboardInterrupt):
            self.close()
        else:
            self.abort()
        return False
