"""docs/python.md's snippet, taken from the page as it is (the python block after the marker
naming this file) and run on a dataset and an npz export built by the real gap-train: what it
prints must match the manifest. The page and this test cannot drift apart."""

import ast
import contextlib
import io
import json
import os
import re
import unittest

import support

DOC = os.path.join(support.SOURCE_DIR, "docs", "python.md")


def snippet():
    with open(DOC) as f:
        text = f.read()
    marker = text.index("tests/python/test_docs_snippet.py")
    m = re.compile(r"```python\n(.*?)```", re.S).search(text, marker)
    if m is None:
        raise AssertionError("docs/python.md: no python block after the test marker")
    return m.group(1)


def shapes(line):
    """The tuples printed on a line, in order."""
    return [ast.literal_eval(t) for t in re.findall(r"\([0-9, ]*\)", line)]


class DocsSnippetTest(unittest.TestCase):
    def setUp(self):
        self.scratch = support.Scratch("py_snippet")
        os.makedirs(self.scratch.path("out"))
        self.ds = support.make_dataset(self.scratch, name=os.path.join("out", "ds"))
        support.run("gap-train", "export", "--format", "npz", "--data", self.ds, "--out", self.scratch.path("out", "ds-npz"))
        self.cwd = os.getcwd()
        os.chdir(self.scratch.dir)

    def tearDown(self):
        os.chdir(self.cwd)
        self.scratch.remove()

    def test_snippet_prints_the_manifest_shapes(self):
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            exec(compile(snippet(), DOC, "exec"), {"__name__": "docs_snippet"})
        lines = out.getvalue().splitlines()
        with open(os.path.join(self.ds, "manifest.json")) as f:
            m = json.load(f)
        n, h = m["num_samples"], m["horizon"]
        first = m["episodes"][0]
        t = first["length"]
        self.assertEqual(lines[0], "samples %d episodes %d" % (n, len(m["episodes"])))
        self.assertEqual(shapes(lines[1]), [(n, 7), (n, h, 8), (n,)])
        cams = [l for l in lines if l.startswith("camera ")]
        self.assertEqual(len(cams), len(m["cameras"]))
        for line, c in zip(cams, m["cameras"]):
            self.assertEqual(line.split()[1], c["name"])
            self.assertEqual(shapes(line), [tuple(c["shape"])])
        ep = next(l for l in lines if l.startswith("episode 0 "))
        self.assertEqual(ep.split()[2:4], [first["task"], first["split"]])
        self.assertEqual(shapes(ep), [(t, 7)])
        npz = ast.literal_eval(next(l for l in lines if l.startswith("npz "))[4:])
        want = {"utime": (t,), "state": (t, 7), "action": (t, h, 8), "expert_phase": (t,), "rho": (t,), "cpd": (t,),
                "ee_quat": (t, 4)}
        want.update({"camera_" + c["name"]: (t, c["height"], c["width"], 3) for c in m["cameras"]})
        self.assertEqual(npz, want)


if __name__ == "__main__":
    unittest.main()
