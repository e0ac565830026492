"""Read rosbag2 MCAP bags without ROS.

Read rosbag2 MCAP bags without ROS: single files, bag directories (metadata.yaml),
split bags, and recordings cut short.

Messages are read sequentially with the mcap library's stream reader, chunk by chunk with
CRCs checked, so a file whose recorder was killed yields every complete chunk and no
partial one. CDR messages are decoded from the schema stored in the file
(mcap-ros2-support), so the message packages need not be installed. A channel whose
encoding cannot be decoded (e.g. ``wrong_format``) is reported by topic and encoding;
the rest of the bag stays readable.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import re
from types import SimpleNamespace
from typing import Callable, Iterator

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
import yaml

from tissue_sim_ros.errors import TissueSimError


__all__ = ['BagReader', 'BagMessage', 'TopicInfo', 'BagError']

RECORD_SIZE_LIMIT = 256 * 1024 * 1024


class BagError(TissueSimError, ValueError):
    """A bag cannot be read as asked; the message names the file, topic or record."""


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a bag.

    Attributes
    ----------
    name, type : str
    message_encoding : str
    offered_qos_profiles : str
    problem : str
        Why it cannot be decoded ("" when it can).
    """

    name: str
    type: str  # noqa: A003 - rosbag2's TopicMetadata.type
    message_encoding: str
    offered_qos_profiles: str
    problem: str = ''


@dataclass(frozen=True)
class BagMessage:
    """One message: raw CDR ``data`` and, when decoded, ``message`` (attribute access)."""

    topic: str
    type: str  # noqa: A003 - rosbag2's TopicMetadata.type
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    message: SimpleNamespace | None


_SERVICE_EVENT = re.compile(r'^(\w+)/srv/(\w+)_Event$')
_SEPARATOR = '\n' + '=' * 80 + '\n'


def service_event_schema(schema: Schema) -> Schema | None:
    """Build the event message of a service event channel.

    rosbag2 stores a service event channel's schema as the .srv text; build the event
    message (ServiceEventInfo info, Request[<=1] request, Response[<=1] response) that the
    CDR data actually holds, so service events decode like any message.
    """
    m = _SERVICE_EVENT.match(schema.name)
    text = schema.data.decode('utf-8', errors='replace')
    if not m or not re.search(r'^---\s*$', text, flags=re.M):
        return None
    from tissue_sim_ros.core.io.msgdefs import definition

    pkg, srv = m.groups()
    base = srv.replace('_', '')  # the vendored parser wants CamelCase names; CDR ignores names
    srv_text, _, deps = text.partition(_SEPARATOR)
    request, response = re.split(r'^---\s*$', srv_text, maxsplit=1, flags=re.M)
    main = (
        f'service_msgs/ServiceEventInfo info\n{base}Request[<=1] request\n{base}Response[<=1]'
        f' response\n{_SEPARATOR}MSG:'
        f' service_msgs/ServiceEventInfo\n{definition("service_msgs/msg/ServiceEventInfo")}'
        f'{_SEPARATOR}MSG:'
        f' {pkg}/{base}Request\n{request.strip()}\n{_SEPARATOR}MSG:'
        f' {pkg}/{base}Response\n{response.strip()}\n'
    )
    if deps:
        main += _SEPARATOR + deps
    return Schema(
        id=schema.id, name=f'{pkg}/msg/{base}Event', encoding=schema.encoding, data=main.encode()
    )


def _natural_key(p: Path):
    return [int(s) if s.isdigit() else s for s in re.split(r'(\d+)', p.name)]


class BagReader:
    """Open a bag: an ``.mcap`` file, or a directory (with or without metadata.yaml).

    Attributes
    ----------
    files : list of Path
        The bag's files in recording order.
    info : dict
        rosbag2 bag information (metadata.yaml, else the last ``rosbag2`` Metadata record).
    custom_data : dict of str to str
    problems : list of str
        What could not be read (truncation, undecodable channels), for the user.
    """

    def __init__(self, path: str | Path) -> None:
        path = Path(path)
        self.path = path
        self.problems: list[str] = []
        self.info: dict = {}
        if path.is_dir():
            meta = path / 'metadata.yaml'
            if meta.is_file():
                try:
                    doc = yaml.safe_load(meta.read_text(encoding='utf-8')) or {}
                    self.info = doc.get('rosbag2_bagfile_information', {}) or {}
                except (yaml.YAMLError, UnicodeDecodeError, AttributeError) as exc:
                    raise BagError(f'{meta}: unreadable metadata.yaml: {exc}') from None
                rel = self.info.get('relative_file_paths') or []
                self.files = [path / r for r in rel]
                missing = [str(f) for f in self.files if not f.is_file()]
                if missing:
                    raise BagError(f'{meta}: lists files that are missing: {", ".join(missing)}')
            else:
                self.files = sorted(path.glob('*.mcap'), key=_natural_key)
            if not self.files:
                raise BagError(f'{path}: no .mcap files in this directory')
        elif path.is_file():
            self.files = [path]
        else:
            raise BagError(f'{path}: no such bag (file or directory)')
        self._decoders = DecoderFactory()
        self.topics: dict[str, TopicInfo] = {}
        self._scan_channels()

    # ------------------------------------------------------------ scanning
    def _records(self, f: Path) -> Iterator:
        try:
            fh = open(f, 'rb')
        except OSError as exc:
            raise BagError(f'{f}: cannot open: {exc.strerror}') from None
        n = 0
        with fh:
            try:
                for rec in StreamReader(
                    fh, validate_crcs=True, record_size_limit=RECORD_SIZE_LIMIT
                ).records:
                    n += 1
                    yield rec
            except (
                McapError,
                EOFError,
                ValueError,
                OverflowError,
                MemoryError,
                KeyError,
                IndexError,
            ) as exc:
                msg = f'{f}: read stopped after {n} records: {type(exc).__name__}: {exc}'.rstrip(
                    ': '
                )
                if msg not in self.problems:
                    self.problems.append(msg)
            except Exception as exc:  # noqa: BLE001 - zstd/lz4/struct errors on corrupt data
                msg = (
                    f'{f}: read stopped after {n} records (corrupt data: {type(exc).__name__}:'
                    f' {exc})'
                )
                if msg not in self.problems:
                    self.problems.append(msg)

    def _scan_channels(self) -> None:
        schemas: dict[tuple[Path, int], Schema] = {}
        for f in self.files:
            for rec in self._records(f):
                if isinstance(rec, Schema):
                    schemas[f, rec.id] = rec
                elif isinstance(rec, Channel) and rec.topic not in self.topics:
                    schema = schemas.get((f, rec.schema_id))
                    type_name = schema.name if schema else ''
                    problem = ''
                    if rec.message_encoding != 'cdr':
                        problem = (
                            f'topic {rec.topic}: message encoding {rec.message_encoding!r} cannot'
                            ' be decoded '
                            f"(expected 'cdr'; type {type_name})"
                        )
                    self.topics[rec.topic] = TopicInfo(
                        rec.topic,
                        type_name,
                        rec.message_encoding,
                        rec.metadata.get('offered_qos_profiles', ''),
                        problem,
                    )
                    if problem:
                        self.problems.append(problem)
                elif isinstance(rec, Metadata) and rec.name == 'rosbag2' and not self.info:
                    self._last_record_info = rec.metadata.get('serialized_metadata', '')
        if not self.info and getattr(self, '_last_record_info', ''):
            try:
                self.info = yaml.safe_load(self._last_record_info) or {}
            except yaml.YAMLError:
                self.problems.append(f'{self.files[-1]}: rosbag2 metadata record is not YAML')

    @property
    def custom_data(self) -> dict:
        return dict(self.info.get('custom_data') or {})

    # ------------------------------------------------------------ messages
    def messages(
        self, topics: list[str] | None = None, decode: bool = True
    ) -> Iterator[BagMessage]:
        """Messages in file order.

        Parameters
        ----------
        topics : list of str or None
            Only these; a requested topic that is missing or cannot be decoded raises
            BagError. None: every topic, undecodable ones skipped (see ``problems``).
        decode : bool
            Also decode each message (``BagMessage.message``).
        """
        if topics is not None:
            for t in topics:
                if t not in self.topics:
                    raise BagError(
                        f'{self.path}: no topic {t!r}; topics: {", ".join(sorted(self.topics))}'
                    )
                if decode and self.topics[t].problem:
                    raise BagError(f'{self.path}: {self.topics[t].problem}')
        wanted = set(topics) if topics is not None else None
        for f in self.files:
            schemas: dict[int, Schema] = {}
            channels: dict[int, Channel] = {}
            decoders: dict[int, Callable | None] = {}
            for rec in self._records(f):
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is None or (wanted is not None and ch.topic not in wanted):
                        continue
                    info = self.topics.get(ch.topic)
                    if info is None or (decode and info.problem):
                        continue
                    msg = None
                    if decode:
                        if rec.channel_id not in decoders:
                            decoders[rec.channel_id] = self._decoder(
                                f, ch, schemas.get(ch.schema_id), wanted
                            )
                        dec = decoders[rec.channel_id]
                        if dec is None:
                            continue
                        try:
                            msg = dec(rec.data)
                        # the decoder raises many exception types on bad CDR
                        except Exception as exc:  # noqa: BLE001
                            raise BagError(
                                f'{f}: topic {ch.topic}: message at log time {rec.log_time} ns '
                                f'does not decode as {info.type}: {exc}'
                            ) from None
                    yield BagMessage(
                        ch.topic, info.type, rec.log_time, rec.publish_time, bytes(rec.data), msg
                    )

    def _decoder(self, f: Path, ch: Channel, schema: Schema | None, wanted: set | None):
        """Return the channel's CDR decoder, or None (problem recorded).

        Raised instead if the topic was asked for.
        """
        problem = ''
        if schema is not None:
            schema = service_event_schema(schema) or schema
        try:
            dec = self._decoders.decoder_for(ch.message_encoding, schema)
            if dec is None:
                problem = f'topic {ch.topic}: no decoder for encoding {ch.message_encoding!r}'
        except Exception as exc:  # noqa: BLE001 - the schema parser raises its own types
            dec = None
            problem = (
                f'topic {ch.topic}: schema {schema.name if schema else "?"} cannot be parsed '
                f'({type(exc).__name__}: {str(exc).strip() or "invalid definition"})'
            )
        if problem:
            if wanted is not None:
                raise BagError(f'{f}: {problem}')
            if problem not in self.problems:
                self.problems.append(problem)
        return dec

    def message_count(self) -> int:
        """Messages actually readable (counts by reading, so truncated files are honest)."""
        return sum(1 for _ in self.messages(decode=False))
