"""Write rosbag2-compatible MCAP bags without ROS (the mcap library does the records).

Layout, as ``ros2 bag record`` (storage mcap, rosbag2 metadata version 8) writes it:
Header (profile ``ros2``), a ``rosbag2`` Metadata record at open, chunks of Schema
(``ros2msg``), Channel (``cdr``, metadata ``offered_qos_profiles`` [+ ``topic_type_hash``])
and Message records, a final ``rosbag2`` Metadata record with the counts, the summary
section, and ``metadata.yaml`` beside the file. Our model and parameters go in rosbag2's
``custom_data`` map so a replay knows what produced the forces.

Messages are given as CDR bytes (a live recorder's raw subscription data, stored as is)
or as objects/dicts serialized with mcap-ros2-support's CDR encoder.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer
from mcap_ros2._dynamic import (
    serialize_dynamic,  # the library's CDR encoder from a message definition
)
import yaml

from tissue_sim_ros import __version__
from tissue_sim_ros.core.io.msgdefs import definition
from tissue_sim_ros.errors import TissueSimError


__all__ = ['BagWriter', 'DEFAULT_QOS_YAML', 'BagWriteError', 'qos_yaml']

_FOREVER = '    sec: 9223372036\n    nsec: 854775807\n'


def qos_yaml(reliability: int, durability: int = 2) -> str:
    """offered_qos_profiles as rosbag2 writes them (history 3 = unknown, depth 0)."""
    return (
        '- history: 3\n  depth: 0\n'
        f'  reliability: {reliability}\n  durability: {durability}\n'
        f'  deadline:\n{_FOREVER}  lifespan:\n{_FOREVER}  liveliness: 1\n'
        f'  liveliness_lease_duration:\n{_FOREVER}  avoid_ros_namespace_conventions: false'
    )


DEFAULT_QOS_YAML = qos_yaml(2)  # best effort, volatile: the 1 kHz sensor-data streams


class BagWriteError(TissueSimError, ValueError):
    """Invalid use of the writer (unknown topic, time going backwards in metadata, ...)."""


@dataclass
class _Topic:
    name: str
    type: str  # noqa: A003 - rosbag2's TopicMetadata.type
    channel_id: int
    schema_id: int
    qos: str
    type_hash: str
    encoder: Any = None
    count: int = 0


@dataclass
class BagWriter:
    """Write one rosbag2 MCAP bag: ``<directory>/<name>_0.mcap`` plus ``metadata.yaml``.

    Parameters
    ----------
    directory : str or Path
        Bag directory (created; must not hold a bag already).
    custom_data : dict of str to str
        Stored in rosbag2 metadata ``custom_data`` (model, parameters, ...).
    compression : str
        ``"zstd"`` (default, like rosbag2's zstd presets) or ``""``.
    chunk_size : int
        Bytes per chunk; a killed recorder loses at most the chunk in progress.
    """

    directory: str | Path
    custom_data: dict = field(default_factory=dict)
    compression: str = 'zstd'
    chunk_size: int = 64 * 1024
    ros_distro: str = 'jazzy'

    def __post_init__(self) -> None:
        self.directory = Path(self.directory)
        if (self.directory / 'metadata.yaml').exists() or list(self.directory.glob('*.mcap')):
            raise BagWriteError(f'{self.directory}: a bag exists there already')
        self.directory.mkdir(parents=True, exist_ok=True)
        self.file_name = f'{self.directory.name}_0.mcap'
        self._fh = open(self.directory / self.file_name, 'wb')
        comp = {'zstd': CompressionType.ZSTD, '': CompressionType.NONE}.get(self.compression)
        if comp is None:
            raise BagWriteError(f"compression = {self.compression!r}; expected 'zstd' or ''")
        self._writer = Writer(self._fh, chunk_size=self.chunk_size, compression=comp)
        self._writer.start(profile='ros2', library=f'tissue_sim_ros {__version__} (python mcap)')
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._first_ns: int | None = None
        self._last_ns: int | None = None
        self._count = 0
        self._closed = False
        self._writer.add_metadata(
            'rosbag2', {'serialized_metadata': self._serialized(final=False)}
        )

    # --------------------------------------------------------------- topics
    def add_topic(
        self,
        name: str,
        type_name: str,
        offered_qos_profiles: str = DEFAULT_QOS_YAML,
        type_hash: str = '',
    ) -> None:
        """Declare a topic; its schema comes from the embedded or installed definition."""
        if name in self._topics:
            return
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                type_name, 'ros2msg', definition(type_name).encode()
            )
        meta = {'offered_qos_profiles': offered_qos_profiles}
        if type_hash:
            meta['topic_type_hash'] = type_hash
        cid = self._writer.register_channel(name, 'cdr', self._schemas[type_name], meta)
        self._topics[name] = _Topic(
            name, type_name, cid, self._schemas[type_name], offered_qos_profiles, type_hash
        )

    # ------------------------------------------------------------- messages
    def write(
        self,
        topic: str,
        log_time_ns: int,
        message: bytes | Any,
        publish_time_ns: int | None = None,
    ) -> None:
        """Append one message (CDR bytes, or an object/dict of the topic's type)."""
        t = self._topics.get(topic)
        if t is None:
            raise BagWriteError(f'topic {topic!r} was not added (add_topic first)')
        if isinstance(message, (bytes, bytearray, memoryview)):
            data = bytes(message)
        else:
            if t.encoder is None:
                t.encoder = serialize_dynamic(t.type, definition(t.type))[t.type]
            data = t.encoder(message)
        log_time_ns = int(log_time_ns)
        self._writer.add_message(
            t.channel_id,
            log_time=log_time_ns,
            publish_time=int(publish_time_ns if publish_time_ns is not None else log_time_ns),
            data=data,
            sequence=t.count,
        )
        t.count += 1
        self._count += 1
        self._first_ns = (
            log_time_ns if self._first_ns is None else min(self._first_ns, log_time_ns)
        )
        self._last_ns = log_time_ns if self._last_ns is None else max(self._last_ns, log_time_ns)

    def flush(self) -> None:
        """Close the chunk in progress and push it to the file (it survives a kill)."""
        self._writer.flush()

    # ------------------------------------------------------------ metadata
    def _info(self, final: bool) -> dict:
        start = self._first_ns if self._first_ns is not None else 0
        duration = (self._last_ns - self._first_ns) if final and self._first_ns is not None else 0
        topics = [
            {
                'topic_metadata': {
                    'name': t.name,
                    'type': t.type,
                    'serialization_format': 'cdr',
                    'offered_qos_profiles': t.qos,
                    'type_description_hash': t.type_hash,
                },
                'message_count': t.count if final else 0,
            }
            for t in self._topics.values()
        ]
        count = self._count if final else 0
        return {
            'version': 8,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start if final else 9223372036854775807},
            'message_count': count,
            'topics_with_message_count': topics,
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.file_name],
            'files': [
                {
                    'path': self.file_name,
                    'starting_time': {'nanoseconds_since_epoch': start},
                    'duration': {'nanoseconds': duration},
                    'message_count': count,
                }
            ],
            'custom_data': {str(k): str(v) for k, v in self.custom_data.items()} or None,
            'ros_distro': self.ros_distro,
        }

    def _serialized(self, final: bool) -> str:
        return yaml.safe_dump(self._info(final), sort_keys=False)

    def close(self) -> Path:
        """Write the final metadata record, the summary and metadata.yaml; return the bag dir."""
        if self._closed:
            return self.directory
        self._writer.flush()  # last chunk first: rosbag2 puts the final metadata after all chunks
        self._writer.add_metadata('rosbag2', {'serialized_metadata': self._serialized(final=True)})
        self._writer.finish()
        self._fh.close()
        (self.directory / 'metadata.yaml').write_text(
            yaml.safe_dump(
                {'rosbag2_bagfile_information': self._info(final=True)}, sort_keys=False
            ),
            encoding='utf-8',
        )
        self._closed = True
        return self.directory

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc) -> None:
        self.close()
