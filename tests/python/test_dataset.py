"""gap_stack.dataset on a dataset gap-train built: shapes from the manifest, the bytes of the
files, episodes, and a clear DatasetError for every kind of broken dataset."""

import json
import os
import shutil
import unittest

import numpy as np

import support
from gap_stack.dataset import Dataset, DatasetError


def write(path, text):
    with open(path, "w") as f:
        f.write(text)


class DatasetTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.scratch = support.Scratch("py_dataset")
        cls.ds_dir = support.make_dataset(cls.scratch)
        with open(os.path.join(cls.ds_dir, "manifest.json")) as f:
            cls.manifest = json.load(f)

    @classmethod
    def tearDownClass(cls):
        cls.scratch.remove()

    def test_shapes_follow_the_manifest(self):
        ds = Dataset(self.ds_dir)
        m = self.manifest
        n, h = m["num_samples"], m["horizon"]
        self.assertGreater(n, 100)
        self.assertEqual(len(ds), n)
        self.assertEqual(ds.state.shape, (n, 7))
        self.assertEqual(ds.action.shape, (n, h, 8))
        self.assertEqual(ds.utime.shape, (n,))
        self.assertEqual(ds.rho.shape, (n,))
        self.assertEqual(ds.ee_quat.shape, (n, 4))
        for c in m["cameras"]:
            self.assertEqual(ds.images(c["name"]).shape, tuple(c["shape"]))
        for name, a in m["arrays"].items():
            self.assertEqual(getattr(ds, name).shape, tuple(a["shape"]), name)
        self.assertEqual(ds.camera_names, ["wrist", "front"])
        self.assertIs(ds.images(0), ds.images("wrist"))

    def test_arrays_are_the_files(self):
        ds = Dataset(self.ds_dir)
        raw = np.fromfile(os.path.join(self.ds_dir, "state.f32"), dtype="<f4").reshape(-1, 7)
        np.testing.assert_array_equal(ds.state, raw)
        self.assertTrue(np.all(np.diff(ds.utime[:ds.episodes[0]["length"]]) > 0))
        self.assertFalse(ds.state.flags.writeable)

    def test_episodes(self):
        ds = Dataset(self.ds_dir)
        self.assertEqual(len(ds.episodes), 3)
        total = 0
        for i, info in enumerate(ds.episodes):
            e = ds.episode(i)
            self.assertEqual(e["info"], info)
            self.assertEqual(e["state"].shape, (info["length"], 7))
            self.assertEqual(e["camera_front"].shape[0], info["length"])
            np.testing.assert_array_equal(e["action"], ds.action[info["start"]:info["start"] + info["length"]])
            total += info["length"]
        self.assertEqual(total, len(ds))
        with self.assertRaises(KeyError):
            ds.images("nope")

    def broken(self, edit):
        """A copy of the dataset with `edit(dir)` applied; returns the DatasetError message."""
        d = self.scratch.path("broken")
        shutil.rmtree(d, ignore_errors=True)
        shutil.copytree(self.ds_dir, d)
        edit(d)
        with self.assertRaises(DatasetError) as cm:
            Dataset(d)
        return str(cm.exception)

    def edit_manifest(self, change):
        def edit(d):
            p = os.path.join(d, "manifest.json")
            with open(p) as f:
                m = json.load(f)
            change(m)
            with open(p, "w") as f:
                json.dump(m, f)
        return edit

    def test_broken_datasets_are_clear_errors(self):
        self.assertIn("no manifest.json", self.broken(lambda d: os.unlink(os.path.join(d, "manifest.json"))))
        self.assertIn("state.f32 has", self.broken(lambda d: os.truncate(os.path.join(d, "state.f32"), 100)))
        self.assertIn("cannot open", self.broken(lambda d: os.unlink(os.path.join(d, "rho.f32"))))
        self.assertIn("bad manifest", self.broken(lambda d: write(os.path.join(d, "manifest.json"), "{")))
        self.assertIn("unsupported version", self.broken(self.edit_manifest(lambda m: m.update(version=9))))
        self.assertIn("not a gap dataset", self.broken(self.edit_manifest(lambda m: m.update(format="x"))))
        self.assertIn("bad manifest", self.broken(self.edit_manifest(lambda m: m.pop("episodes"))))
        self.assertIn("not contiguous", self.broken(self.edit_manifest(lambda m: m["episodes"][1].update(start=5))))
        self.assertIn("do not cover", self.broken(self.edit_manifest(lambda m: m.update(num_samples=m["num_samples"] + 1))))
        self.assertIn("bad shapes", self.broken(self.edit_manifest(lambda m: m.update(horizon=0))))


if __name__ == "__main__":
    unittest.main()
