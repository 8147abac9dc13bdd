"""gap_stack.study: the dose-response reading of a gathered study.json (Spearman's rho of
success against a training diagnostic over every policy, with a bootstrap interval)."""

import io
import json
import os
import unittest
from contextlib import redirect_stdout, redirect_stderr

from gap_stack import study
from support import Scratch


def make_study(rows):
    """rows: {method: ([hi/lo per seed], [ood success % per seed])} -> a study.json dict."""
    return {"table": [{"method": m, "setting": "ood", "per_seed_percent": s} for m, (_, s) in rows.items()],
            "training": [{"method": m, "adam_proprio_hi_over_lo": {"per_seed": x}} for m, (x, _) in rows.items()]}


class SpearmanTest(unittest.TestCase):
    def test_known_values(self):
        self.assertAlmostEqual(study.spearman([1, 2, 3, 4], [10, 20, 30, 40]), 1.0)
        self.assertAlmostEqual(study.spearman([1, 2, 3, 4], [4, 3, 2, 1]), -1.0)
        # ties share their mean rank: ranks (0.5, 0.5, 2, 3) against (0, 1, 2, 3)
        self.assertAlmostEqual(study.spearman([1, 1, 2, 3], [1, 2, 3, 4]), 0.9486832980505138)
        self.assertIsNone(study.spearman([1, 1, 1], [1, 2, 3]))


class DoseResponseTest(unittest.TestCase):
    def test_a_monotone_study_is_rho_minus_one_and_its_interval_excludes_zero(self):
        s = make_study({"concat": ([1.5, 1.4, 1.45], [60, 62, 61]), "gap": ([1.1, 1.0, 1.2], [70, 72, 68]),
                        "eq5": ([0.5, 0.4, 0.45], [80, 84, 82])})
        r = study.dose_response(s, "ood")
        self.assertEqual(r["policies"], 9)
        self.assertAlmostEqual(r["spearman"], -1.0)
        self.assertLess(r["ci95"][1], 0)
        self.assertEqual(study.dose_response(s, "ood"), r)  # deterministic

    def test_unrelated_success_has_an_interval_around_zero(self):
        xs = [0.1 * i for i in range(30)]
        ys = [(i * 7) % 30 for i in range(30)]  # a permutation unrelated to the order of xs
        s = make_study({"m%d" % i: ([xs[i]], [ys[i]]) for i in range(30)})
        r = study.dose_response(s, "ood")
        self.assertLess(r["ci95"][0], 0)
        self.assertGreater(r["ci95"][1], 0)

    def test_methods_without_the_diagnostic_or_with_missing_seeds_are_left_out(self):
        s = make_study({"concat": ([1.5, 1.4], [60, 62]), "gap": ([1.1], [70, 72]), "eq5": ([0.5, 0.4], [80, 84])})
        s["table"].append({"method": "vision", "setting": "ood", "per_seed_percent": [90, 91]})
        r = study.dose_response(s, "ood")
        self.assertEqual(r["methods"], ["concat", "eq5"])
        self.assertEqual(r["policies"], 4)
        self.assertIsNone(study.dose_response(s, "id")["spearman"])  # no such setting: no policies


class CommandLineTest(unittest.TestCase):
    def setUp(self):
        self.s = Scratch("study_py")

    def tearDown(self):
        self.s.remove()

    def test_prints_one_line_and_bad_files_are_exit_codes(self):
        p = self.s.path("study.json")
        with open(p, "w") as f:
            json.dump(make_study({"a": ([1, 2, 3], [30, 20, 10]), "b": ([4, 5, 6], [5, 4, 3])}), f)
        out = io.StringIO()
        with redirect_stdout(out):
            self.assertEqual(study.main([p]), 0)
        self.assertIn("6 policies (2 methods)", out.getvalue())
        self.assertIn("= -1.00", out.getvalue())
        with open(self.s.path("bad.json"), "w") as f:
            f.write("{cut")
        err = io.StringIO()
        with redirect_stderr(err):
            self.assertEqual(study.main([self.s.path("bad.json")]), 1)
            self.assertEqual(study.main([self.s.path("nope.json")]), 2)
        self.assertEqual(len(err.getvalue().splitlines()), 2)


if __name__ == "__main__":
    unittest.main()
