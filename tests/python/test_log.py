"""gap_stack.log and gap_stack.lcm_types: decoding our types, and hostile input (bad payloads,
damaged logs) as a counted failure, never an exception. The event-for-event comparison with
the C++ reader is test_python_log (C++, ctest)."""

import os
import random
import struct
import unittest

import gap  # the generated types (build/python)
from gap_stack import lcm_types
from gap_stack.log import LogReader, channel_counts

SYNC = struct.pack(">I", 0xEDA1DA01)


def event(number, channel, data, stamp=0):
    c = channel.encode()
    return SYNC + struct.pack(">qqII", number, stamp, len(c), len(data)) + c + data


def episode_msg():
    m = gap.episode_t()
    m.task, m.placement, m.perturbation = "pick_place", "id", ""
    m.event, m.episode, m.seed, m.success, m.steps = 2, 3, 7, True, 41
    return m


class TypesTest(unittest.TestCase):
    def test_every_type_round_trips(self):
        types = lcm_types.load_types()
        self.assertGreaterEqual(len(types), 10)
        for fp, cls in types.items():
            msg = cls()
            for slot in cls.__slots__:  # strings need a value that encodes; byte arrays bytes
                if isinstance(getattr(msg, slot), str):
                    setattr(msg, slot, b"" if slot == "data" else "x")
            data = msg.encode()
            self.assertEqual(data[:8], fp)
            self.assertEqual(type(lcm_types.decode(data)), cls)

    def test_hostile_payloads_are_decode_errors(self):
        good = episode_msg().encode()
        self.assertEqual(lcm_types.decode(good).steps, 41)
        cases = [good[:-1], good + b"\0", good[:8], b"", b"1234567", b"\0" * 64]
        # a zero, a negative and a huge string length (the task's length field at byte 8 + 25)
        for n in (0, -1, 0x7FFFFFFF):
            cases.append(good[:33] + struct.pack(">i", n) + good[37:])
        for data in cases:
            with self.assertRaises(lcm_types.DecodeError, msg=repr(data[:40])):
                lcm_types.decode(data)

    def test_random_corruption_never_escapes(self):
        rng = random.Random(19)
        a = gap.action_chunk_t()
        a.source, a.horizon, a.num_joints = "expert:test", 3, 2
        a.position, a.orientation = [(0.1, 0.2, 0.3)] * 3, [(1.0, 0, 0, 0)] * 3
        a.gripper, a.joint_q = [0.5] * 3, [(0.0, 1.0)] * 3
        good = a.encode()
        for _ in range(3000):
            b = bytearray(good)
            for _ in range(rng.randint(1, 4)):
                b[rng.randrange(8, len(b))] = rng.randrange(256)
            b = bytes(b[:rng.randint(8, len(b))]) if rng.random() < 0.3 else bytes(b)
            try:
                lcm_types.decode(b)
            except lcm_types.DecodeError:
                pass


class ReaderTest(unittest.TestCase):
    def setUp(self):
        import tempfile
        fd, self.path = tempfile.mkstemp(suffix=".lcmlog")
        os.close(fd)

    def tearDown(self):
        os.unlink(self.path)

    def write(self, data):
        with open(self.path, "wb") as f:
            f.write(data)

    def test_events_and_counts(self):
        ep = episode_msg().encode()
        self.write(event(0, "EPISODE", ep) + event(1, "OTHER", b"lcm self test") + event(2, "EPISODE", ep[:-3]))
        c = channel_counts(self.path)
        self.assertEqual(c["events"], 3)
        self.assertEqual(c["channels"]["EPISODE"], {"events": 2, "decoded": 1, "decode_failures": 1, "unknown_type": 0})
        self.assertEqual(c["channels"]["OTHER"]["unknown_type"], 1)
        with LogReader(self.path) as r:
            evs = list(r)
            self.assertEqual([e.event_number for e in evs], [0, 1, 2])
            self.assertEqual(r.decode(evs[0]).task, "pick_place")
            self.assertIsNone(r.decode(evs[2]))

    def test_damage_is_skipped_and_counted(self):
        ep = episode_msg().encode()
        good = event(0, "EPISODE", ep)
        self.write(good + b"garbage\xed\xa1" + good + good[:-5])
        with LogReader(self.path) as r:
            self.assertEqual(len(list(r)), 2)
            self.assertEqual(r.stats.corrupt_regions, 1)
            self.assertTrue(r.stats.truncated_tail)
            self.assertEqual(r.stats.bytes_skipped, 9 + len(good) - 5)

    def test_random_files_never_raise(self):
        rng = random.Random(7)
        ep = event(0, "EPISODE", episode_msg().encode())
        for _ in range(200):
            parts = []
            for _ in range(rng.randint(0, 6)):
                p = bytearray(ep if rng.random() < 0.6 else bytes(rng.randrange(256) for _ in range(rng.randint(1, 60))))
                if rng.random() < 0.4:
                    p[rng.randrange(len(p))] = rng.randrange(256)
                parts.append(bytes(p))
            self.write(b"".join(parts))
            c = channel_counts(self.path)
            self.assertLessEqual(c["events"], len(parts))

    def test_not_a_file(self):
        with self.assertRaises(OSError):
            LogReader("/nonexistent/x.lcmlog")
        with self.assertRaises(OSError):
            LogReader(os.path.dirname(self.path))


if __name__ == "__main__":
    unittest.main()
