"""Shared helpers of the Python tests: the build's executables and a synthetic dataset built
by the real gap-train (once per test module)."""

import os
import shutil
import subprocess
import tempfile

SOURCE_DIR = os.environ.get("GAP_SOURCE_DIR", os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..")))
BINARY_DIR = os.environ.get("GAP_BINARY_DIR", os.path.join(SOURCE_DIR, "build"))
BIN = os.path.join(BINARY_DIR, "bin")


def run(*args, check=True):
    """Runs build/bin/ARGS[0] with the rest; returns the CompletedProcess (text)."""
    p = subprocess.run([os.path.join(BIN, args[0])] + [str(a) for a in args[1:]],
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=240)
    if check and p.returncode != 0:
        raise AssertionError("%s exited %d:\n%s%s" % (" ".join(map(str, args)), p.returncode, p.stdout, p.stderr))
    return p


class Scratch:
    """A temporary directory, removed at the end."""

    def __init__(self, name):
        self.dir = tempfile.mkdtemp(prefix="gap_%s_%d_" % (name, os.getpid()))

    def path(self, *parts):
        return os.path.join(self.dir, *parts)

    def remove(self):
        shutil.rmtree(self.dir, ignore_errors=True)


def make_dataset(scratch, episodes=3, name="ds"):
    """A synthetic log -> a dataset with gap-train (synthetic, dataset); returns its path."""
    log = scratch.path(name + ".lcmlog")
    out = scratch.path(name)
    run("gap-train", "synthetic", "--out", log, "--episodes", episodes)
    run("gap-train", "dataset", "--logs", log, "--out", out, "--no-progress")
    return out
