"""gap_stack.rollouts: where recorded rollouts end. On real lockstep rollouts of the scripted
expert (gap-eval --record; cut short by --time-limit to end in each outcome), on hand-made
logs for the thresholds, and on hostile logs (NaN poses, garbage, another task)."""

import io
import json
import math
import os
import struct
import unittest
from contextlib import redirect_stdout, redirect_stderr

import gap  # the generated types (build/python)
from gap_stack import rollouts
from support import Scratch, run

SYNC = struct.pack(">I", 0xEDA1DA01)


def event(number, channel, data):
    c = channel.encode()
    return SYNC + struct.pack(">qqII", number, 0, len(c), len(data)) + c + data


def sim_task(pin, hole, t):
    m = gap.sim_task_t()
    m.task, m.placement, m.elapsed_s = "threading", "id", t
    m.num_objects = 2
    m.object_name = ["pin", "hole"]
    m.object_position = [list(pin), list(hole)]
    m.object_orientation = [[1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]]
    return m.encode()


def stop(success):
    m = gap.episode_t()
    m.task, m.placement, m.perturbation = "threading", "id", ""
    m.event, m.success = gap.episode_t.EVENT_STOP, success
    return m.encode()


def write_log(path, pins, hole=(0.4, 0.1, 0.02), success=None, extra=b""):
    with open(path, "wb") as f:
        n = 0
        for i, p in enumerate(pins):
            f.write(event(n, "SIM_TASK", sim_task(p, hole, 0.1 * i)))
            n += 1
        if success is not None:
            f.write(event(n, "EPISODE", stop(success)))
        f.write(extra)


class ExpertRolloutsTest(unittest.TestCase):
    """The expert's own threading rollouts, whole and cut short at known moments (lockstep
    is deterministic: the cut lands in the same phase every time)."""

    @classmethod
    def setUpClass(cls):
        cls.s = Scratch("rollouts")
        cls.dirs = {}
        for name, limit in (("whole", None), ("cut1.5", 1.5), ("cut4.5", 4.5), ("cut6.5", 6.5)):
            out = cls.s.path(name)
            args = ["gap-eval", "--policy", "expert", "--task", "threading", "--episodes", 1,
                    "--out", out, "--record", os.path.join(out, "rec")]
            if limit is not None:
                args += ["--time-limit", limit]
            run(*args)
            cls.dirs[name] = os.path.join(out, "rec")

    @classmethod
    def tearDownClass(cls):
        cls.s.remove()

    def outcome(self, name):
        s = rollouts.summarise(self.dirs[name], "threading")
        self.assertEqual(s["rollouts"], 1)
        return s["rows"][0]

    def test_the_whole_rollout_succeeds_with_the_pin_in_the_hole(self):
        r = self.outcome("whole")
        self.assertEqual(r["outcome"], "success")
        self.assertLess(r["final_xy_m"], 0.008)  # the task's own criterion (sim_bridge world.cpp)
        self.assertLess(r["min_xy_lifted_m"], 0.008)

    def test_cut_before_the_grasp_never_lifted(self):
        r = self.outcome("cut1.5")
        self.assertEqual(r["outcome"], "never lifted")
        self.assertIsNone(r["min_xy_lifted_m"])

    def test_cut_while_carrying_ends_elsewhere(self):
        r = self.outcome("cut4.5")
        self.assertEqual(r["outcome"], "elsewhere")
        self.assertGreater(r["max_rise_m"], 0.05)
        self.assertGreater(r["final_xy_m"], 0.02)

    def test_cut_above_the_hole_ends_over_the_target(self):
        r = self.outcome("cut6.5")
        self.assertEqual(r["outcome"], "over target")
        self.assertLess(r["final_xy_m"], 0.02)
        self.assertGreater(r["final_z_m"], 0.06)  # still held above it

    def test_the_command_line_prints_one_row_per_directory(self):
        out = io.StringIO()
        with redirect_stdout(out):
            self.assertEqual(rollouts.main(["--json", "--task", "threading", self.dirs["whole"], self.dirs["cut6.5"]]), 0)
        lines = [json.loads(x) for x in out.getvalue().splitlines()]
        self.assertEqual([x["outcomes"]["success"] for x in lines], [1, 0])
        self.assertEqual([x["outcomes"]["over target"] for x in lines], [0, 1])


class HandMadeLogsTest(unittest.TestCase):
    def setUp(self):
        self.s = Scratch("rollouts_hand")

    def tearDown(self):
        self.s.remove()

    def test_thresholds(self):
        up = [(0.3, 0.1, 0.02), (0.35, 0.1, 0.08)]
        write_log(self.s.path("near.lcmlog"), up + [(0.41, 0.1, 0.055)], success=False)  # 1 cm off, on the rim
        write_log(self.s.path("far.lcmlog"), up + [(0.43, 0.1, 0.01)], success=False)   # 3 cm off, dropped
        write_log(self.s.path("low.lcmlog"), [(0.3, 0.1, 0.02), (0.3, 0.1, 0.045)])      # rose 2.5 cm only
        write_log(self.s.path("won.lcmlog"), up + [(0.4, 0.1, 0.03)], success=True)
        s = rollouts.summarise(self.s.dir, "threading")
        by = {r["log"]: r for r in s["rows"]}
        self.assertEqual(by["near.lcmlog"]["outcome"], "over target")
        self.assertAlmostEqual(by["near.lcmlog"]["final_xy_m"], 0.01)
        self.assertAlmostEqual(by["near.lcmlog"]["min_xy_lifted_m"], 0.01)  # at z 0.055 it is still 3.5 cm up
        self.assertEqual(by["far.lcmlog"]["outcome"], "elsewhere")
        self.assertEqual(by["low.lcmlog"]["outcome"], "never lifted")
        self.assertEqual(by["won.lcmlog"]["outcome"], "success")
        self.assertEqual(s["outcomes"], {"success": 1, "never lifted": 1, "over target": 1, "elsewhere": 1})
        self.assertAlmostEqual(s["median_final_z_over_target_m"], 0.055)

    def test_hostile_logs_are_skipped_or_read_past(self):
        # NaN poses are ignored; garbage after the events is read past; another task's log and
        # an empty file have no rollout; none raises.
        write_log(self.s.path("nan.lcmlog"), [(0.3, 0.1, 0.02), (math.nan, 0.1, 0.5), (0.3, 0.1, 0.021)],
                  extra=os.urandom(300))
        with open(self.s.path("empty.lcmlog"), "wb"):
            pass
        with open(self.s.path("garbage.lcmlog"), "wb") as f:
            f.write(os.urandom(4096))
        s = rollouts.summarise(self.s.dir, "threading")
        self.assertEqual(s["rollouts"], 1)
        self.assertEqual(s["rows"][0]["outcome"], "never lifted")
        self.assertAlmostEqual(s["rows"][0]["max_rise_m"], 0.001)
        self.assertEqual(rollouts.summarise(self.s.dir, "pick_place")["rollouts"], 0)  # no cylinder here

    def test_a_missing_directory_is_exit_2(self):
        err = io.StringIO()
        with redirect_stderr(err):
            self.assertEqual(rollouts.main(["--task", "threading", self.s.path("nope")]), 2)
        self.assertIn("not a directory", err.getvalue())


if __name__ == "__main__":
    unittest.main()
