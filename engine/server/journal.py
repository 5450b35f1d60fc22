"""The durable record of state ops: a CRC-framed, fsynced journal plus atomic snapshots.

A record is ``<u32 length><u32 CRC32>`` then the msgpack payload of one op with its sequence
number ``seq``. :meth:`Journal.append` returns only once the record is on disk, so an op
the engine acknowledged survives ``kill -9``. :meth:`Journal.snapshot` writes every op that
rebuilds the state to ``snapshot`` atomically and empties the journal. On start-up
:meth:`Journal.recover` replays the snapshot's ops and the journal's newer ones; the journal
is replayed up to its first bad record (truncated, failing its CRC, empty, not a msgpack op,
or an op that does not apply), and everything from there on is moved aside and reported.
"""

import logging
import os
import struct
import time
import zlib
from pathlib import Path

from engine.core.files import atomic_write
from engine.errors import CodecError, StateError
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
        After :meth:`recover`: ``{"offset", "bytes", "moved_to", "reason"}`` of a journal tail
        set aside.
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

    def recover(self, apply):
        """Replay the snapshot, then the journal, through ``apply(op)``; opens the journal for appending.

        Returns ``(snapshot ops, journal ops)``, the counts replayed. A journal record that
        cannot be read or whose op ``apply`` refuses ends the replay: it and everything after
        it are set aside (:attr:`corrupt_tail`), so the engine starts on the good prefix.

        Raises
        ------
        StateError
            ``state_corrupt`` when the snapshot itself is damaged (it is never half-written,
            so that means outside interference: the engine refuses to guess).
        """
        snapshot_ops = self._read_snapshot()
        try:
            for op in snapshot_ops:
                apply(op)
        except Exception as exc:  # noqa: BLE001 - a snapshot that does not replay is damaged
            raise self._corrupt_snapshot(f"{type(exc).__name__}: {exc}") from exc
        replayed = self._replay_journal(apply) if self.path.exists() else 0
        self._file = open(self.path, "ab")
        return len(snapshot_ops), replayed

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
            raise self._corrupt_snapshot("bad header or CRC")
        try:
            saved = decode_arrays(unpack(body))
        except CodecError as exc:
            raise self._corrupt_snapshot(exc.message) from exc
        if not (isinstance(saved, dict) and isinstance(saved.get("seq"), int) and isinstance(saved.get("ops"), list)):
            raise self._corrupt_snapshot("not a snapshot map with 'seq' and 'ops'")
        self._seq = saved["seq"]
        return saved["ops"]

    def _corrupt_snapshot(self, reason):
        return StateError(f"the snapshot {self.directory / 'snapshot'} is corrupt ({reason}); refusing to "
                          "start on it (move it away to start from the journal alone)")

    def _replay_journal(self, apply):
        """Apply the journal's ops newer than the snapshot; sets a bad tail aside. Returns the count."""
        data = self.path.read_bytes()
        replayed, offset = 0, 0
        while offset < len(data):
            op, reason = _record(data, offset)
            if op is not None and op["seq"] > self._seq:  # older ones are already in the snapshot
                try:
                    apply(op)
                except Exception as exc:  # noqa: BLE001 - any op that does not replay ends the good prefix
                    op, reason = None, f"op {op.get('op')!r} does not apply ({type(exc).__name__}: {exc})"
                else:
                    replayed += 1
                    self._seq = op["seq"]
            if op is None:
                self._set_aside(data, offset, reason)
                break
            offset += _HEADER.size + _HEADER.unpack_from(data, offset)[0]
        return replayed

    def _set_aside(self, data, offset, reason):
        """Move the bad tail of the journal to ``journal.corrupt-<time>`` and keep the good part."""
        aside = self.path.with_name(f"journal.corrupt-{time.strftime('%Y%m%dT%H%M%S')}-{offset}")
        atomic_write(aside, data[offset:], durable=True)
        atomic_write(self.path, data[:offset], durable=True)
        self.corrupt_tail = {"offset": offset, "bytes": len(data) - offset, "moved_to": str(aside),
                             "reason": reason}
        log.error("journal %s: %d corrupt or truncated byte(s) at offset %d were NOT loaded (%s); "
                  "moved to %s", self.path, len(data) - offset, offset, reason, aside)


def _frame_ok(record):
    """Whether ``record`` starts with a whole frame: a non-empty payload matching its CRC32.

    An empty payload never comes from :meth:`Journal.append` (every op is a msgpack map), and
    zero length with CRC 0 is exactly what a block of zero bytes looks like.
    """
    if len(record) < _HEADER.size:
        return False
    length, crc = _HEADER.unpack_from(record)
    payload = record[_HEADER.size:_HEADER.size + length]
    return length > 0 and len(payload) == length and zlib.crc32(payload) == crc


def _record(data, offset):
    """``(op, None)`` for the journal record at ``offset``, or ``(None, reason)`` if it is bad."""
    record = memoryview(data)[offset:]
    if not _frame_ok(record):
        whole = len(record) >= _HEADER.size and len(record) - _HEADER.size >= _HEADER.unpack_from(record)[0]
        return None, "bad frame (empty, or CRC mismatch)" if whole else "truncated record"
    length = _HEADER.unpack_from(record)[0]
    try:
        op = decode_arrays(unpack(bytes(record[_HEADER.size:_HEADER.size + length])))
    except CodecError as exc:
        return None, f"payload is not a msgpack op ({exc.message})"
    if not (isinstance(op, dict) and isinstance(op.get("op"), str) and isinstance(op.get("seq"), int)):
        return None, "payload is not an op map with 'op' and 'seq'"
    return op, None
