"""A pure-Python reader of LCM log files (the lcm-logger / gap-record format) that survives
damage, event for event as the C++ reader does (trainer/src/lcm_log.cpp, lcm_log.hpp).

Event layout (big-endian): sync 0xEDA1DA01 (u32), event number (i64), timestamp (i64, the
logger's receive wall-clock us), channel length (i32), data length (i32), channel, data.

Each event is validated (sync word, channel of 1-255 printable characters, payload inside
the file, and the next event starting with a sync word, or else no valid event hidden inside
this one's payload); on failure the reader resynchronises on the next sync word that starts a
valid event and counts what it skipped (LogStats). A damaged log is never an exception: an
unreadable file is (OSError).

    from gap_stack.log import LogReader
    with LogReader("run.lcmlog") as log:
        for ev in log:                   # LogEvent(event_number, timestamp, channel, data, offset)
            msg = log.decode(ev)         # a gap.* message, or None (counted in log.stats)
    python3 -m gap_stack.log run.lcmlog [--json]     # messages per channel
"""

import collections
import json
import mmap
import os
import stat
import struct
import sys

from . import lcm_types

SYNC_WORD = 0xEDA1DA01
MAX_CHANNEL_LENGTH = 255
_HEADER = 28
_SYNC = struct.Struct(">I")
_HEAD = struct.Struct(">IqqII")

LogEvent = collections.namedtuple("LogEvent", "event_number timestamp channel data offset")
LogEvent.__doc__ = ("One event. timestamp: [us] receive time written by the logger (not the message utime); "
                    "data: a memoryview into the mapped file, valid while the reader is open; offset: the byte "
                    "offset of its sync word.")


class LogStats:
    """What the reader met (the C++ LogReadStats) and, when decode() is used, per channel."""

    def __init__(self):
        self.events = 0            # valid events returned
        self.corrupt_regions = 0   # damaged stretches skipped by resynchronisation (not the tail)
        self.bytes_skipped = 0     # bytes inside those stretches and the tail
        self.truncated_tail = False  # the file ends inside an event (e.g. the logger was killed)
        self.decoded = collections.Counter()         # per channel: decoded messages
        self.decode_failures = collections.Counter()  # per channel: our fingerprint, bad payload
        self.unknown_type = collections.Counter()    # per channel: not one of our types

    def as_dict(self):
        return {"events": self.events, "corrupt_regions": self.corrupt_regions,
                "bytes_skipped": self.bytes_skipped, "truncated_tail": self.truncated_tail,
                "decoded": dict(self.decoded), "decode_failures": dict(self.decode_failures),
                "unknown_type": dict(self.unknown_type)}


class LogReader:
    """Reads one log file front to back (an iterator of LogEvent). Maps the file read-only."""

    def __init__(self, path, types_path=None):
        self.path = str(path)
        self.stats = LogStats()
        self._types_path = types_path
        self._types = None
        self._pos = 0
        if not stat.S_ISREG(os.stat(self.path).st_mode):  # before open(): a FIFO would block
            raise OSError("not a regular file: %s" % self.path)
        with open(self.path, "rb") as f:
            self._size = os.fstat(f.fileno()).st_size
            self._mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) if self._size > 0 else b""
        self._view = memoryview(self._mm)

    def close(self):
        self._view.release()
        if isinstance(self._mm, mmap.mmap):
            try:
                self._mm.close()
            except BufferError:  # an event's data is still referenced; the map closes with it
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __iter__(self):
        return self

    @property
    def size(self):
        return self._size

    @property
    def position(self):
        return self._pos

    def starts_with_sync(self):
        """True when the file starts with a sync word (a cheap "is this an LCM log" test)."""
        return self._size >= 4 and _SYNC.unpack_from(self._mm, 0)[0] == SYNC_WORD

    def _parse_at(self, pos, lenient):
        """The event at `pos` or None (the C++ parse_at)."""
        mm, size = self._mm, self._size
        if size - pos < 4 or _SYNC.unpack_from(mm, pos)[0] != SYNC_WORD:
            return None
        if size - pos < _HEADER:
            return None
        _, number, stamp, chan_len, data_len = _HEAD.unpack_from(mm, pos)
        if chan_len == 0 or chan_len > MAX_CHANNEL_LENGTH or data_len > 0x7FFFFFFF:
            return None
        end = pos + _HEADER + chan_len + data_len
        if end > size:
            return None  # truncated, or a corrupted length: the caller resynchronises
        chan = mm[pos + _HEADER:pos + _HEADER + chan_len]
        if any(c < 0x21 or c > 0x7E for c in chan):
            return None  # channel names are printable, no spaces
        # The next event should start right here unless the file ends. If it does not, either
        # this event's length is corrupted (then it swallows a valid event that starts inside
        # it: reject) or the next event is damaged (nothing valid inside: accept, so damage
        # costs one event, not two).
        if end + 4 <= size and _SYNC.unpack_from(mm, end)[0] != SYNC_WORD:
            if not lenient:
                return None
            q = pos + 1
            while q + 4 <= end:
                hit = mm.find(b"\xed", q, end)
                if hit < 0:
                    break
                q = hit
                if self._parse_at(q, False) is not None:
                    return None
                q += 1
        data = self._view[pos + _HEADER + chan_len:end]
        return LogEvent(number, stamp, chan.decode("ascii"), data, pos)

    def __next__(self):
        ev = self.next()
        if ev is None:
            raise StopIteration
        return ev

    def next(self):
        """The next valid event, or None at the end of the file."""
        if self._pos >= self._size:
            return None
        ev = self._parse_at(self._pos, True)
        if ev is not None:
            self._pos = ev.offset + _HEADER + len(ev.channel) + len(ev.data)
            self.stats.events += 1
            return ev
        bad = self._pos
        p = bad + 1
        while p < self._size:
            hit = self._mm.find(b"\xed", p)
            if hit < 0:
                break
            p = hit
            ev = self._parse_at(p, True)
            if ev is not None:
                self.stats.corrupt_regions += 1
                self.stats.bytes_skipped += p - bad
                self._pos = p + _HEADER + len(ev.channel) + len(ev.data)
                self.stats.events += 1
                return ev
            p += 1
        # Nothing valid behind the damage: the file ends inside an event (or in garbage).
        self.stats.truncated_tail = True
        self.stats.bytes_skipped += self._size - bad
        self._pos = self._size
        return None

    def decode(self, event):
        """The event's message (a gap.* object), or None: not one of our types, or a payload
        that does not decode (both counted per channel in stats)."""
        if self._types is None:
            self._types = lcm_types.load_types(self._types_path)
        if lcm_types.type_of(event.data, self._types) is None:
            self.stats.unknown_type[event.channel] += 1
            return None
        try:
            msg = lcm_types.decode(event.data, self._types)
        except lcm_types.DecodeError:
            self.stats.decode_failures[event.channel] += 1
            return None
        self.stats.decoded[event.channel] += 1
        return msg


def channel_counts(path, types_path=None):
    """{"channels": {channel: {"events", "decoded", "decode_failures", "unknown_type"}}, and the
    reader's stats} for one log: every event read and decoded."""
    with LogReader(path, types_path) as log:
        events = collections.Counter()
        for ev in log:
            events[ev.channel] += 1
            log.decode(ev)
        s = log.stats
        out = {"file": str(path), "events": s.events, "corrupt_regions": s.corrupt_regions,
               "bytes_skipped": s.bytes_skipped, "truncated_tail": s.truncated_tail, "channels": {}}
        for ch in sorted(events):
            out["channels"][ch] = {"events": events[ch], "decoded": s.decoded[ch],
                                   "decode_failures": s.decode_failures[ch], "unknown_type": s.unknown_type[ch]}
        return out


def main(argv=None):
    import argparse
    p = argparse.ArgumentParser(prog="python3 -m gap_stack.log",
                                description="Messages per channel in LCM logs, decoded with gap-stack's types.")
    p.add_argument("logs", nargs="+", help="LCM log files")
    p.add_argument("--json", action="store_true", help="one JSON object per file")
    p.add_argument("--types", default=None, help="folder holding the generated package gap (default: PYTHONPATH)")
    a = p.parse_args(argv)
    code = 0
    for path in a.logs:
        try:
            c = channel_counts(path, a.types)
        except OSError as e:
            print("gap_stack.log: cannot read %s: %s" % (path, e.strerror or e), file=sys.stderr)
            code = 1
            continue
        except ImportError as e:
            print(str(e), file=sys.stderr)
            return 2
        if a.json:
            print(json.dumps(c, sort_keys=True))
            continue
        print("%s: %d events, %d corrupt regions, %d bytes skipped%s" % (
            path, c["events"], c["corrupt_regions"], c["bytes_skipped"], ", truncated tail" if c["truncated_tail"] else ""))
        for ch, n in c["channels"].items():
            print("  %-16s %8d events %8d decoded %6d bad %6d other types" % (
                ch, n["events"], n["decoded"], n["decode_failures"], n["unknown_type"]))
    return code


if __name__ == "__main__":
    sys.exit(main())
