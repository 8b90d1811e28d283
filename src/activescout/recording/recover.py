"""Rebuild an episode log cut off by a hard kill into a complete MCAP file.

A run stopped by an exception or Ctrl-C closes its log (summary, footer). One killed
hard (SIGKILL, out of memory, power loss) leaves the chunks it had flushed, one per
control step (``mcap_log.EpisodeLog.end_step``), and a cut-off tail: streaming readers
read such a file, but the mcap library's default reader (``make_reader``, which starts
from the footer) raises, and Rerun's plain MCAP import shows an empty recording.

:func:`recover_log` streams the records with the mcap library's ``StreamReader`` up to
the first one that is not whole, keeps every schema, channel, metadata record and every
message of each whole chunk (a chunk is kept entire or not at all: its CRC is checked),
and writes them, chunk for chunk, into a new file through the mcap ``Writer``, which
adds the summary, indexes and footer. The cut-off original stays beside it as
``episode.mcap.partial`` (the suffix keeps it out of anything that looks for ``*.mcap``).

A log whose writer is still alive (its ``flock``, see ``mcap_log.lock_for_writing``)
is a running episode, not a crash, and is left alone.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import struct
from dataclasses import dataclass
from pathlib import Path

from activescout.errors import UserError
from activescout.recording import run_folder as rf
from activescout.recording.mcap_log import STEP_NS, is_being_written, open_writer

MAGIC = b"\x89MCAP0\r\n"
FOOTER_OPCODE, FOOTER_BODY_BYTES = 0x02, 20  # summary start, summary offset start, crc
FOOTER_TAIL = b"".join([bytes([FOOTER_OPCODE]), struct.pack("<Q", FOOTER_BODY_BYTES)])
TAIL_BYTES = 1 + 8 + FOOTER_BODY_BYTES + len(MAGIC)  # footer record + closing magic
PARTIAL_SUFFIX = ".partial"
WORK_SUFFIX = ".recovering"


@dataclass(frozen=True)
class Recovery:
    """What a rebuilt log holds."""

    log: Path  # the rebuilt, complete file (the original path)
    original: Path  # the cut-off file, kept
    messages: int
    steps: int  # control steps with at least one message (log time = step x STEP_NS)
    last_step: int | None
    chunks: int
    schemas: int
    channels: int

    def describe(self) -> str:
        last = "" if self.last_step is None else f", steps 0-{self.last_step}"
        return (
            f"{self.log}: recovered {self.steps} control steps ({self.messages} messages"
            f"{last}) of a log cut off by a hard kill; the original is kept as "
            f"{self.original.name}"
        )


def has_magic(path: Path) -> bool:
    with open(path, "rb") as f:
        return f.read(len(MAGIC)) == MAGIC


def is_complete(path: Path) -> bool:
    """True for a finished MCAP: it ends in a footer record and the closing magic."""
    size = Path(path).stat().st_size
    if size < len(MAGIC) + TAIL_BYTES:
        return False
    with open(path, "rb") as f:
        f.seek(size - TAIL_BYTES)
        tail = f.read(TAIL_BYTES)
    return tail.startswith(FOOTER_TAIL) and tail.endswith(MAGIC)


def cut_logs(run_dir: Path) -> list[Path]:
    """The run's MCAP logs (the episode's, a pretraining flight's) that have no footer
    and no live writer: what a hard kill left."""
    return [
        p
        for p in sorted(Path(run_dir).glob("*.mcap"))
        if has_magic(p) and not is_complete(p) and not is_being_written(p)
    ]


def recover_run(run_dir: Path) -> list[Recovery]:
    """Recover every cut-off log of a run folder; ``[]`` when all are complete.

    Errors (:class:`UserError`): no such folder, no episode log, a log that is not an
    MCAP file, a log still being written by a running episode."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise UserError(f"run folder {run_dir} does not exist; give a folder made by "
                        f"`activescout run`")
    logs = sorted(run_dir.glob("*.mcap"))
    if not logs:
        raise UserError(f"{run_dir} has no {rf.LOG}; give a run folder made by `activescout run`")
    return [r for r in (recover_log(p) for p in logs) if r is not None]


def recover_log(path: Path) -> Recovery | None:
    """Rebuild one cut-off log in place (the original kept as ``*.partial``); ``None``
    when it is complete already."""
    path = Path(path)
    _check_recoverable(path)
    if is_complete(path):
        return None
    original = path.with_name(path.name + PARTIAL_SUFFIX)
    if original.exists():
        raise UserError(
            f"{original} exists already (a kept original of an earlier recovery); move it "
            f"away, then recover again"
        )
    work = path.with_name(path.name + WORK_SUFFIX)
    try:
        counts = _rewrite(path, work)
        _keep(path, original)
        os.replace(work, path)  # atomic: the log is the cut file or the rebuilt one
    except OSError as exc:
        raise UserError(f"cannot rebuild {path}: {exc.strerror or exc}; check the folder "
                        f"is writable") from exc
    finally:
        with contextlib.suppress(FileNotFoundError):
            work.unlink()
    return Recovery(log=path, original=original, **counts)


def _keep(path: Path, original: Path) -> None:
    """A second name for the cut-off file (a hard link; a copy where links fail), so that
    ``path`` exists at every moment of the recovery."""
    try:
        os.link(path, original)
    except OSError:
        shutil.copy2(path, original)


def _check_recoverable(path: Path) -> None:
    if not path.is_file():
        raise UserError(f"{path} does not exist; give a run folder made by `activescout run`")
    if path.stat().st_size == 0:
        raise UserError(f"{path} is empty: the run was stopped before it wrote its log; "
                        f"run it again")
    if not has_magic(path):
        raise UserError(f"{path} is not an MCAP file (no MCAP magic at its start); give the "
                        f"episode log of a run made by `activescout run`")
    if is_being_written(path):
        raise UserError(f"{path} is still being written by a running episode; wait for it "
                        f"to end (or stop it), then recover")


def _rewrite(source: Path, target: Path) -> dict:
    """Every whole record of ``source`` into a complete MCAP at ``target``."""
    from mcap.records import Channel, Header, Message, Metadata, Schema

    schema_ids: dict[int, int] = {0: 0}  # 0: a channel without schema
    channel_ids: dict[int, int] = {}
    times: set[int] = set()
    messages = chunks = 0
    with open(source, "rb") as src, open(target, "wb") as out:
        writer = open_writer(out)
        started = False
        for record in _whole_records(src, source.stat().st_size):
            batch = record.records if isinstance(record, _WholeChunk) else [record]
            for r in batch:
                if isinstance(r, Header) and not started:
                    writer.start(profile=r.profile, library=r.library)
                    started = True
                    continue
                if not started:  # a header is the first record of every MCAP
                    writer.start()
                    started = True
                if isinstance(r, Schema) and r.id not in schema_ids:
                    schema_ids[r.id] = writer.register_schema(r.name, r.encoding, r.data)
                elif isinstance(r, Channel) and r.id not in channel_ids:
                    channel_ids[r.id] = writer.register_channel(
                        r.topic, r.message_encoding, schema_ids.get(r.schema_id, 0), r.metadata
                    )
                elif isinstance(r, Message) and r.channel_id in channel_ids:
                    writer.add_message(
                        channel_ids[r.channel_id], r.log_time, r.data, r.publish_time, r.sequence
                    )
                    times.add(r.log_time)
                    messages += 1
                elif isinstance(r, Metadata):
                    writer.add_metadata(r.name, r.metadata)
            if isinstance(record, _WholeChunk):
                writer.flush()  # the rebuilt file keeps one chunk per source chunk
                chunks += 1
        if not started:
            writer.start()
        writer.finish()
        out.flush()
        os.fsync(out.fileno())
    steps = sorted({t // STEP_NS for t in times})
    return dict(
        messages=messages,
        steps=len(steps),
        last_step=steps[-1] if steps else None,
        chunks=chunks,
        schemas=len(schema_ids) - 1,
        channels=len(channel_ids),
    )


@dataclass
class _WholeChunk:
    records: list


def _whole_records(stream, size_bytes: int):
    """The records of a (possibly cut-off) MCAP stream up to the first one that is not
    whole; a chunk comes as one :class:`_WholeChunk` of its records once its data has
    decompressed and matched its CRC."""
    import zstandard
    from mcap.exceptions import McapError
    from mcap.records import Chunk, DataEnd, Footer
    from mcap.stream_reader import StreamReader, breakup_chunk

    # A cut leaves a length field of garbage or of a record longer than the rest of the
    # file: bounding record lengths by the file size ends the stream there.
    records = StreamReader(stream, emit_chunks=True, record_size_limit=size_bytes).records
    broken = (McapError, ValueError, EOFError, struct.error, zstandard.ZstdError)
    while True:
        try:
            record = next(records)
            if isinstance(record, Chunk):
                record = _WholeChunk(breakup_chunk(record, validate_crc=True))
        except StopIteration:
            return
        except broken:  # the cut: nothing after it can be framed
            return
        if isinstance(record, DataEnd | Footer):
            return
        yield record
