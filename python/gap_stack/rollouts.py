"""Where recorded rollouts end: the outcome of each `gap-eval --record` log, from its SIM_TASK
stream (privileged object poses) and its EPISODE end event.

A success rate says how often a policy succeeds, not where the others fail. For the tasks that
move one object onto or into another, this reads each rollout's log and sorts it into one of

    success         EPISODE end says success
    never lifted    the moved object never rose `lift_m` above where it started
    over target     ended within `near_m` (xy) of the target but not a success: brought
                    there, then not placed / inserted (held above it, or resting on its rim)
    elsewhere       lifted, then ended farther away (dropped, carried off)

with, per rollout, the closest xy distance to the target while the object was lifted and the
final height of the object above the table. From a shell:

    python3 -m gap_stack.rollouts --task threading DIR [DIR ...]   # a table per directory
    python3 -m gap_stack.rollouts --json --task threading DIR      # one JSON object per directory
"""

import argparse
import glob
import json
import math
import os
import sys

from .log import LogReader

# task -> (moved object, target): the bodies SIM_TASK reports (sim_bridge/src/tasks.cpp).
TASK_OBJECTS = {
    "pick_place": ("cylinder", "target"),
    "assembly": ("nut", "peg"),
    "threading": ("pin", "hole"),
    "push_wall": ("puck", "target"),
    "stack": ("red_cube", "green_cube"),
}

OUTCOMES = ("success", "never lifted", "over target", "elsewhere")


def rollout_outcome(path, task, lift_m=0.03, near_m=0.02):
    """The outcome of one recorded rollout (a dict), or None when the log has no SIM_TASK with
    both of the task's bodies (another task's log, or one cut before its first SIM_TASK)."""
    moved, target = TASK_OBJECTS[task]
    start_z = None
    max_rise = 0.0
    min_xy_lifted = None
    last = None
    success = None
    with LogReader(path) as reader:
        for ev in reader:
            if ev.channel not in ("SIM_TASK", "EPISODE"):
                continue
            m = reader.decode(ev)
            if m is None:
                continue
            if ev.channel == "EPISODE":
                if m.event == m.EVENT_STOP:  # the end of the rollout, with its verdict
                    success = bool(m.success)
                continue
            pos = dict(zip(m.object_name, m.object_position))
            if moved not in pos or target not in pos:
                continue
            p, t = pos[moved], pos[target]
            if not all(math.isfinite(v) for v in list(p) + list(t)):
                continue
            if start_z is None:
                start_z = p[2]
            rise = p[2] - start_z
            max_rise = max(max_rise, rise)
            dxy = math.hypot(p[0] - t[0], p[1] - t[1])
            if rise > lift_m:
                min_xy_lifted = dxy if min_xy_lifted is None else min(min_xy_lifted, dxy)
            last = (dxy, p[2])
    if last is None:
        return None
    if success:
        outcome = "success"
    elif max_rise <= lift_m:
        outcome = "never lifted"
    elif last[0] <= near_m:
        outcome = "over target"
    else:
        outcome = "elsewhere"
    return {"log": os.path.basename(path), "outcome": outcome, "success": bool(success),
            "max_rise_m": max_rise, "min_xy_lifted_m": min_xy_lifted,
            "final_xy_m": last[0], "final_z_m": last[1]}


def _median(xs):
    xs = sorted(xs)
    if not xs:
        return None
    n = len(xs)
    return xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])


def summarise(directory, task, **kw):
    """Every *.lcmlog in `directory`: the count per outcome, medians, and the rows."""
    rows = []
    for f in sorted(glob.glob(os.path.join(directory, "*.lcmlog"))):
        r = rollout_outcome(f, task, **kw)
        if r is not None:
            rows.append(r)
    counts = {o: sum(1 for r in rows if r["outcome"] == o) for o in OUTCOMES}
    lifted = [r["min_xy_lifted_m"] for r in rows if r["min_xy_lifted_m"] is not None]
    over = [r["final_z_m"] for r in rows if r["outcome"] == "over target"]
    return {"directory": directory, "task": task, "rollouts": len(rows), "outcomes": counts,
            "median_min_xy_lifted_m": _median(lifted), "median_final_z_over_target_m": _median(over),
            "rows": rows}


def _mm(x):
    return "-" if x is None else "%.1f" % (1000 * x)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python3 -m gap_stack.rollouts",
                                 description="Where recorded rollouts (gap-eval --record) end.")
    ap.add_argument("--task", required=True, choices=sorted(TASK_OBJECTS))
    ap.add_argument("--json", action="store_true", help="one JSON object per directory")
    ap.add_argument("--lift-m", type=float, default=0.03, help="rise that counts as lifted [m]")
    ap.add_argument("--near-m", type=float, default=0.02, help="xy distance that counts as over the target [m]")
    ap.add_argument("dirs", nargs="+")
    a = ap.parse_args(argv)
    for d in a.dirs:
        if not os.path.isdir(d):
            print("gap_stack.rollouts: %s: not a directory" % d, file=sys.stderr)
            return 2
    for d in a.dirs:
        s = summarise(d, a.task, lift_m=a.lift_m, near_m=a.near_m)
        if a.json:
            print(json.dumps(s))
            continue
        print("%s: %d rollouts; %s" % (d, s["rollouts"], ", ".join("%s %d" % (o, s["outcomes"][o]) for o in OUTCOMES)))
        print("  closest xy to the %s while lifted: median %s mm; final height over the target: median %s mm"
              % (TASK_OBJECTS[a.task][1], _mm(s["median_min_xy_lifted_m"]), _mm(s["median_final_z_over_target_m"])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
