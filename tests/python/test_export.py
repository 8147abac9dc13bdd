"""gap-train export (npz, lerobot) as a process: what the files hold is the dataset, read back
with numpy and gap_stack.export; failures leave nothing behind."""

import glob
import json
import os
import random
import struct
import unittest

import numpy as np

import support
from gap_stack import export
from gap_stack.parquet import ParquetError, read_parquet
from gap_stack.dataset import Dataset


def mp4_frames(path):
    """Video frames in an mp4 (the sample count of its stsz box), without a decoder."""
    with open(path, "rb") as f:
        data = f.read()

    def boxes(lo, hi):
        while lo + 8 <= hi:
            size, kind = struct.unpack(">I4s", data[lo:lo + 8])
            head = 8
            if size == 1:
                size, head = struct.unpack(">Q", data[lo + 8:lo + 16])[0], 16
            elif size == 0:
                size = hi - lo
            if size < head:
                return
            yield kind, lo + head, lo + size
            lo += size

    def find(kind, lo, hi, path_):
        for k, a, b in boxes(lo, hi):
            if k == path_[0]:
                if len(path_) == 1:
                    return a, b
                r = find(kind, a, b, path_[1:])
                if r:
                    return r
        return None

    r = find(b"stsz", 0, len(data), [b"moov", b"trak", b"mdia", b"minf", b"stbl", b"stsz"])
    if r is None:
        raise AssertionError("%s: no moov/trak/.../stsz box" % path)
    return struct.unpack(">I", data[r[0] + 8:r[0] + 12])[0]  # version/flags, sample_size, sample_count


class ExportTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.scratch = support.Scratch("py_export")
        cls.ds_dir = support.make_dataset(cls.scratch)
        cls.ds = Dataset(cls.ds_dir)

    @classmethod
    def tearDownClass(cls):
        cls.scratch.remove()

    def export(self, fmt, name, *extra):
        out = self.scratch.path(name)
        p = support.run("gap-train", "export", "--format", fmt, "--data", self.ds_dir, "--out", out, *extra)
        report = json.loads(p.stdout)
        self.assertEqual(report["episodes"], len(self.ds.episodes))
        self.assertEqual(report["frames"], len(self.ds))
        self.assertEqual(report["fps"], 10.0)
        return out

    def test_npz_holds_the_dataset(self):
        ex = export.NpzExport(self.export("npz", "npz"))
        self.assertEqual(len(ex), len(self.ds.episodes))
        self.assertEqual(ex.index["num_samples"], len(self.ds))
        for i in range(len(ex)):
            want = self.ds.episode(i)
            got = ex.episode(i)
            self.assertEqual(ex.index["episodes"][i]["length"], want["info"]["length"])
            for k in ("utime", "state", "ee_quat", "action", "expert_phase", "rho", "cpd", "camera_wrist", "camera_front"):
                self.assertEqual(got[k].dtype, want[k].dtype, k)
                np.testing.assert_array_equal(got[k], want[k], err_msg=k)

    def test_lerobot_layout(self):
        le = export.LeRobotExport(self.export("lerobot", "lerobot"))
        info = le.info
        self.assertEqual(info["codebase_version"], "v2.0")
        self.assertEqual(info["total_episodes"], len(self.ds.episodes))
        self.assertEqual(info["total_frames"], len(self.ds))
        self.assertEqual(info["total_videos"], 2 * len(self.ds.episodes))
        self.assertEqual([t["task"] for t in le.tasks], ["synthetic"])
        self.assertEqual(info["features"]["observation.images.wrist"]["shape"], [96, 96, 3])
        index = 0
        for i, ep in enumerate(le.episodes):
            want = self.ds.episode(i)
            n = want["info"]["length"]
            self.assertEqual(ep["length"], n)
            f = le.frames(i)  # the parquet file, through gap_stack.parquet
            self.assertTrue(le.data_path(i).endswith("data/chunk-000/episode_%06d.parquet" % i))
            np.testing.assert_array_equal(f["observation.state"], want["state"])
            np.testing.assert_array_equal(f["observation.ee_quat"], want["ee_quat"])
            np.testing.assert_array_equal(f["action"], want["action"][:, 0, :])
            np.testing.assert_array_equal(f["action_chunk"].reshape(n, -1, 8), want["action"])
            np.testing.assert_array_equal(f["utime"], want["utime"])
            np.testing.assert_array_equal(f["rho"], want["rho"])
            np.testing.assert_array_equal(f["cpd"], want["cpd"].astype(bool))
            np.testing.assert_array_equal(f["expert_phase"], want["expert_phase"])
            np.testing.assert_array_equal(f["task_index"], np.zeros(n))
            np.testing.assert_array_equal(f["frame_index"], np.arange(n))
            np.testing.assert_array_equal(f["index"], np.arange(index, index + n))
            np.testing.assert_array_equal(f["episode_index"], np.full(n, i))
            self.assertEqual(list(f["next.done"]).count(True), 1)
            self.assertTrue(f["next.done"][-1])
            np.testing.assert_allclose(f["timestamp"], (want["utime"] - want["utime"][0]) / 1e6, atol=1e-6)
            for cam in ("wrist", "front"):
                self.assertEqual(mp4_frames(le.video_path(i, "observation.images." + cam)), n)
            index += n
        s = le.stats["observation.state"]
        np.testing.assert_allclose(s["mean"], np.asarray(self.ds.state, dtype=np.float64).mean(axis=0), rtol=1e-5, atol=1e-6)

    def test_parquet_reader_refuses_damage(self):
        le = export.LeRobotExport(self.export("lerobot", "lerobot-damage", "--no-videos"))
        with open(le.data_path(0), "rb") as f:
            good = f.read()
        bad = self.scratch.path("bad.parquet")
        rng = random.Random(19)
        cases = [b"", b"PAR1", good[:-1], good[:len(good) // 2] + good[-8:], b"PAR1" + bytes(100) + b"PAR1"]
        for _ in range(300):  # flipped bytes in the footer, where the structure is
            b = bytearray(good)
            for _ in range(rng.randint(1, 3)):
                b[rng.randrange(max(4, len(b) - 1500), len(b) - 8)] = rng.randrange(256)
            cases.append(bytes(b))
        for data in cases:
            with open(bad, "wb") as f:
                f.write(data)
            try:
                read_parquet(bad)
            except ParquetError:
                pass

    def test_lerobot_without_videos(self):
        le = export.LeRobotExport(self.export("lerobot", "lerobot-novideo", "--no-videos"))
        self.assertIsNone(le.info["video_path"])
        self.assertFalse(os.path.exists(os.path.join(le.dir, "videos")))
        self.assertNotIn("observation.images.wrist", le.info["features"])
        np.testing.assert_array_equal(le.frames(1)["observation.state"], self.ds.episode(1)["state"])

    def test_failures_leave_nothing(self):
        out = self.scratch.path("x")
        # A --data that is not there is a usage error (exit 2); one that is there but broken, a failure (exit 1).
        p = support.run("gap-train", "export", "--format", "npz", "--data", self.scratch.path("nope"), "--out", out, check=False)
        self.assertEqual(p.returncode, 2)
        self.assertIn("no such directory", p.stderr)
        self.assertFalse(os.path.exists(out))
        # A dataset whose camera file is short: an error, no OUT, no temporary directory.
        broken = self.scratch.path("broken-ds")
        support.run("gap-train", "dataset", "--logs", self.scratch.path("ds.lcmlog"), "--out", broken, "--no-progress")
        os.truncate(os.path.join(broken, "camera_front.u8"), 1000)
        p = support.run("gap-train", "export", "--format", "lerobot", "--data", broken, "--out", out, check=False)
        self.assertEqual(p.returncode, 1)
        self.assertFalse(os.path.exists(out))
        self.assertEqual(glob.glob(self.scratch.path(".x.tmp-*")), [])
        # Usage errors: exit 2.
        for args in (["--format", "parquet", "--data", self.ds_dir, "--out", out], ["--format", "npz", "--data", self.ds_dir],
                     ["--format", "npz", "--data", self.ds_dir, "--out", self.ds_dir], ["--bogus"]):
            p = support.run("gap-train", "export", *args, check=False)
            self.assertEqual(p.returncode, 2, args)
        self.assertFalse(os.path.exists(out))
        self.assertEqual(support.run("gap-train", "export", "--help").returncode, 0)

    def test_odd_frame_sizes_need_no_videos(self):
        odd = self.scratch.path("odd-ds")
        support.run("gap-train", "dataset", "--logs", self.scratch.path("ds.lcmlog"), "--out", odd, "--no-progress",
                    "--width", 33, "--height", 24)
        out = self.scratch.path("odd") + "/"  # a trailing slash names the same directory
        p = support.run("gap-train", "export", "--format", "lerobot", "--data", odd, "--out", out, check=False)
        self.assertEqual(p.returncode, 2)
        self.assertIn("even sizes", p.stderr)
        self.assertFalse(os.path.exists(out))
        support.run("gap-train", "export", "--format", "lerobot", "--data", odd, "--out", out, "--no-videos")
        self.assertEqual(export.LeRobotExport(out).info["total_videos"], 0)


if __name__ == "__main__":
    unittest.main()
