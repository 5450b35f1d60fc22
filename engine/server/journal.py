"""The durable record of state ops: a CRC-framed, fsynced journal plus atomic snapshots.

A record is ``<u32 length><u32 CRC32>`` then the msgpack payload of one op with its sequence
number ``seq``. :meth:`Journal.append` returns only once the record is on disk, so an op
the engine acknowledged survives ``kill -9``. :meth:`Journal.snapshot` writes every op that
rebuilds the state to ``snapshot`` atomically and empties the journal. On start-up
:meth:`Journal.recover` returns the snapshot's ops and the journal's newer ones; a truncated
or corrupt journal tail is never replayed: it is moved aside and reported.
"""

import logging
import os
import struct
import time
import zlib
from pathlib import Path

from engine.core.files import atomic_write
from engine.errors import StateError
from engine.wire.codec import decode_arrays, pack, unpack

log = logging.getLogger(__name__)

_HEADER = struct.Struct("<II")  # payload length, CRC32 of the payload
_SNAPSHOT_MAGIC = b"RIGLESS-SNAPSHOT-1\n"


class Journal:
    """The journal and snapshot files of one state directory.

    Parameters
    ----------
    directory : str or os.PathLike
        Created if missing; holds ``journal`` and ``snapshot``.

    Attributes
    ----------
    corrupt_tail : dict or None
        After :meth:`recover`: ``{"offset", "bytes", "moved_to"}`` of a journal tail set aside.
    """

    def __init__(self, directory):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.corrupt_tail = None
        self._seq = 0
        self._file = None

    @property
    def path(self):
        return self.directory / "journal"

    def recover(self):
        """``(snapshot ops, journal ops)`` to replay in that order; opens the journal for appending.

        Raises
        ------
        StateError
            ``state_corrupt`` when the snapshot itself is damaged (it is never half-written,
            so that means outside interference: the engine refuses to guess).
        """
        snapshot_ops = self._read_snapshot()
        journal_ops = self._read_journal() if self.path.exists() else []
        self._file = open(self.path, "ab")
        return snapshot_ops, journal_ops

    def append(self, op):
        """Write ``op`` (a plain-data map) as the next record and fsync it."""
        self._seq += 1
        payload = pack(dict(op, seq=self._seq), float_dtype="<f8")
        self._file.write(_HEADER.pack(len(payload), zlib.crc32(payload)) + payload)
        self._file.flush()
        os.fsync(self._file.fileno())

    def snapshot(self, ops):
        """Replace the snapshot by ``ops`` (the whole state) and start an empty journal."""
        body = pack({"seq": self._seq, "ops": ops}, float_dtype="<f8")
        atomic_write(self.directory / "snapshot",
                     _SNAPSHOT_MAGIC + _HEADER.pack(len(body), zlib.crc32(body)) + body, durable=True)
        self._file.close()
        atomic_write(self.path, b"", durable=True)
        self._file = open(self.path, "ab")

    def close(self):
        if self._file is not None:
            self._file.close()
            self._file = None

    def _read_snapshot(self):
        snapshot = self.directory / "snapshot"
        if not snapshot.exists():
            return []
        data = snapshot.read_bytes()
        body = data[len(_SNAPSHOT_MAGIC) + _HEADER.size:]
        if not data.startswith(_SNAPSHOT_MAGIC) or not _frame_ok(data[len(_SNAPSHOT_MAGIC):]):
            raise StateError(f"the snapshot {snapshot} is corrupt; refusing to start on it "
                             "(move it away to start from the journal alone)")
        saved = decode_arrays(unpack(body))
        self._seq = saved["seq"]
        return saved["ops"]

    def _read_journal(self):
        """The journal's ops newer than the snapshot; sets a bad tail aside."""
        data = self.path.read_bytes()
        ops, offset = [], 0
        while offset < len(data):
            record = data[offset:]
            if not _frame_ok(record):
                self._set_aside(data, offset)
                break
            length = _HEADER.unpack_from(record)[0]
            op = decode_arrays(unpack(record[_HEADER.size:_HEADER.size + length]))
            if op.get("seq", 0) > self._seq:  # older ones are already in the snapshot
                ops.append(op)
                self._seq = op["seq"]
            offset += _HEADER.size + length
        return ops

    def _set_aside(self, data, offset):
        """Move the bad tail of the journal to ``journal.corrupt-<time>`` and keep the good part."""
        aside = self.path.with_name(f"journal.corrupt-{time.strftime('%Y%m%dT%H%M%S')}")
        atomic_write(aside, data[offset:], durable=True)
        atomic_write(self.path, data[:offset], durable=True)
        self.corrupt_tail = {"offset": offset, "bytes": len(data) - offset, "moved_to": str(aside)}
        log.error("journal %s: %d corrupt or truncated byte(s) at offset %d were NOT loaded; "
                  "moved to %s", self.path, len(data) - offset, offset, aside)


def _frame_ok(record):
    if len(record) < _HEADER.size:
        return False
    length, crc = _HEADER.unpack_from(record)
    payload = record[_HEADER.size:_HEADER.size + length]
    return len(payload) == length and zlib.crc32(payload) == crc
