"""A numpy reader of gap datasets (docs/dataset-format.md; the C++ reader is
gap::trainer::Dataset, trainer/src/dataset.cpp). Every array is a read-only numpy.memmap.

    from gap_stack.dataset import Dataset
    ds = Dataset("out/ds")
    ds.state.shape                       # (N, 7)
    ds.action.shape                      # (N, L, 8)
    ds.images("wrist").shape             # (N, H, W, 3) uint8
    for ep in ds.episodes:               # dicts of the manifest: start, length, task, split, ...
        e = ds.episode(0)                # {"state": (T, 7), "action": ..., "rho": ..., "camera_wrist": ...}

Opening checks what the C++ reader checks (format, version, shapes, a contiguous episode table
covering N, every file's size) and raises DatasetError with the reason.
"""

import json
import os

import numpy as np

FORMAT = "gap-dataset"
VERSION = 1
STATE_DIM = 7
ACTION_DIM = 8


class DatasetError(ValueError):
    """A directory that is not a valid gap dataset; the message says why."""


def _map(path, dtype, shape):
    expected = int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
    try:
        size = os.stat(path).st_size
    except OSError as e:
        raise DatasetError("dataset: cannot open %s: %s" % (path, e.strerror)) from None
    if size != expected:
        raise DatasetError("dataset: %s has %d bytes, the manifest says %d" % (path, size, expected))
    if expected == 0:  # numpy cannot map an empty file
        return np.zeros(shape, dtype=dtype)
    return np.memmap(path, dtype=dtype, mode="r", shape=tuple(shape))


class Dataset:
    """A read-only, memory-mapped gap dataset.

    Attributes: dir, manifest (the parsed manifest.json), num_samples, horizon, cameras (the
    manifest's camera dicts), episodes (its episode dicts), stats (normalisation statistics);
    arrays utime (N,) int64, state (N, 7) float32, ee_quat (N, 4) float32 or None (datasets built
    before it), action (N, L, 8) float32, expert_phase (N,) int32, rho (N,) float32, cpd (N,) uint8.
    """

    def __init__(self, directory):
        self.dir = str(directory)
        path = os.path.join(self.dir, "manifest.json")
        try:
            with open(path, "rb") as f:
                text = f.read()
        except OSError:
            raise DatasetError("dataset: no manifest.json in %s (not a dataset, or unfinished)" % self.dir) from None
        try:
            m = json.loads(text)
            self._check(m)
        except (ValueError, KeyError, TypeError, AttributeError) as e:
            if isinstance(e, DatasetError):
                raise
            raise DatasetError("dataset: bad manifest in %s: %s" % (self.dir, e)) from None
        self.manifest = m
        n, h = self.num_samples, self.horizon
        j = lambda name: os.path.join(self.dir, name)  # noqa: E731
        self.utime = _map(j("utime.i64"), "<i8", (n,))
        self.state = _map(j("state.f32"), "<f4", (n, STATE_DIM))
        self.ee_quat = _map(j("ee_quat.f32"), "<f4", (n, 4)) if "ee_quat" in m.get("arrays", {}) else None
        self.action = _map(j("action.f32"), "<f4", (n, h, ACTION_DIM))
        self.expert_phase = _map(j("expert_phase.i32"), "<i4", (n,))
        self.rho = _map(j("rho.f32"), "<f4", (n,))
        self.cpd = _map(j("cpd.u8"), "u1", (n,))
        self._images = {c["name"]: _map(j("camera_%s.u8" % c["name"]), "u1", (n, c["height"], c["width"], 3))
                        for c in self.cameras}

    def _check(self, m):
        if m["format"] != FORMAT:
            raise DatasetError("dataset: not a gap dataset: %s" % self.dir)
        if m["version"] != VERSION:
            raise DatasetError("dataset: unsupported version %r" % (m["version"],))
        self.num_samples = int(m["num_samples"])
        self.horizon = int(m["horizon"])
        if self.num_samples < 0 or self.horizon < 1 or m["state_dim"] != STATE_DIM or m["action_dim"] != ACTION_DIM:
            raise DatasetError("dataset: bad shapes in manifest")
        self.cameras = list(m["cameras"])
        for c in self.cameras:
            name, w, h = c["name"], int(c["width"]), int(c["height"])
            if not isinstance(name, str) or not name or "/" in name or w < 1 or h < 1:
                raise DatasetError("dataset: bad camera entry %r" % (c,))
        self.episodes = list(m["episodes"])
        nxt = 0
        for e in self.episodes:
            if int(e["start"]) != nxt or int(e["length"]) < 1:
                raise DatasetError("dataset: episode table is not contiguous")
            nxt += int(e["length"])
        if nxt != self.num_samples:
            raise DatasetError("dataset: episodes do not cover num_samples")
        self.stats = m["stats"]

    def __len__(self):
        return self.num_samples

    @property
    def camera_names(self):
        return [c["name"] for c in self.cameras]

    def images(self, camera):
        """Frames of camera `camera` (a name such as "wrist", or an index): (N, H, W, 3) uint8 RGB."""
        if isinstance(camera, int):
            camera = self.cameras[camera]["name"]
        try:
            return self._images[camera]
        except KeyError:
            raise KeyError("dataset: no camera %r (have %s)" % (camera, ", ".join(self._images) or "none")) from None

    def episode(self, e):
        """Episode `e` (index into episodes) as views: utime, state, ee_quat (if any), action,
        expert_phase, rho, cpd and camera_<name> per camera, plus "info" (its manifest row)."""
        info = self.episodes[e]
        s = slice(int(info["start"]), int(info["start"]) + int(info["length"]))
        out = {"info": info, "utime": self.utime[s], "state": self.state[s], "action": self.action[s],
               "expert_phase": self.expert_phase[s], "rho": self.rho[s], "cpd": self.cpd[s]}
        if self.ee_quat is not None:
            out["ee_quat"] = self.ee_quat[s]
        for name, arr in self._images.items():
            out["camera_" + name] = arr[s]
        return out
