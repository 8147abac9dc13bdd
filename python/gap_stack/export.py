"""Readers of `gap-train export` output (docs/python.md, "Export formats").

    from gap_stack import export
    ex = export.NpzExport("out/ds-npz")          # --format npz
    ex.index["episodes"][0]["length"]
    ep = ex.episode(0)                            # numpy.load(...): ep["state"], ep["action"], ep["camera_wrist"], ...
    le = export.LeRobotExport("out/ds-lerobot")   # --format lerobot
    le.info["features"], le.episodes[0], le.frames(0)["observation.state"], le.video_path(0, "observation.images.wrist")

frames() reads the parquet data files with gap_stack.parquet (no pyarrow needed); with pyarrow,
pyarrow.parquet.read_table(le.data_path(e)) reads the same files.
"""

import json
import os

import numpy as np

from .parquet import read_parquet


class NpzExport:
    """OUT/index.json + OUT/episode_NNNNNN.npz."""

    def __init__(self, directory):
        self.dir = str(directory)
        with open(os.path.join(self.dir, "index.json")) as f:
            self.index = json.load(f)
        if self.index.get("format") != "gap-export-npz":
            raise ValueError("%s: not a gap npz export" % self.dir)

    def __len__(self):
        return len(self.index["episodes"])

    def episode(self, e):
        """The arrays of episode `e` (a numpy NpzFile; index it by name)."""
        return np.load(os.path.join(self.dir, self.index["episodes"][e]["file"]))


class LeRobotExport:
    """A LeRobot v2.0 dataset folder: meta/*.json(l), data/chunk-CCC/*.parquet, videos/.../*.mp4."""

    def __init__(self, directory):
        self.dir = str(directory)
        meta = os.path.join(self.dir, "meta")
        with open(os.path.join(meta, "info.json")) as f:
            self.info = json.load(f)
        with open(os.path.join(meta, "episodes.jsonl")) as f:
            self.episodes = [json.loads(line) for line in f if line.strip()]
        with open(os.path.join(meta, "tasks.jsonl")) as f:
            self.tasks = [json.loads(line) for line in f if line.strip()]
        with open(os.path.join(meta, "stats.json")) as f:
            self.stats = json.load(f)

    def _path(self, template, e, **kw):
        chunk = e // int(self.info["chunks_size"])
        return os.path.join(self.dir, template.format(episode_chunk=chunk, episode_index=e, **kw))

    def data_path(self, e):
        """The parquet file of episode `e`."""
        return self._path(self.info["data_path"], e)

    def frames(self, e):
        """The per-frame columns of episode `e`: {name: numpy array}, lists as (T, n)
        ("observation.state" (T, 7), "action" (T, 8), "action_chunk" (T, L * 8), ...)."""
        return read_parquet(self.data_path(e))

    def video_path(self, e, video_key):
        """The mp4 of camera `video_key` ("observation.images.wrist") for episode `e`."""
        if not self.info.get("video_path"):
            raise ValueError("%s: exported with --no-videos (no camera streams)" % self.dir)
        return self._path(self.info["video_path"], e, video_key=video_key)
