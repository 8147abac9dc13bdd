#!/usr/bin/python3
"""Compares two autograd-profiler chrome traces op by op (gap-bench train --profile-dir).

usage: compare_profiles.py cpp-cpu-small.trace py-cpu-small.trace [--steps N] [--top K]
For each op name: calls and self time (ms) per step on each side, sorted by the largest
absolute difference; then the totals. Self time = the event's duration minus that of the
events nested directly in it on the same thread.
"""
import argparse
import collections
import json


def load(path):
    with open(path) as f:
        data = json.load(f)
    events = data["traceEvents"] if isinstance(data, dict) else data
    by_tid = collections.defaultdict(list)
    for e in events:
        if e.get("ph") == "X" and "dur" in e:
            by_tid[e.get("tid", 0)].append(e)
    calls = collections.Counter()
    self_us = collections.Counter()
    for evs in by_tid.values():
        evs.sort(key=lambda e: (float(e["ts"]), -float(e["dur"])))
        stack = []  # [end, name, child_time]
        def close(item):
            end, name, dur, child = item
            self_us[name] += dur - child
        for e in evs:
            ts, dur = float(e["ts"]), float(e["dur"])
            while stack and stack[-1][0] <= ts:
                close(stack.pop())
            if stack:
                stack[-1][3] += dur
            calls[e["name"]] += 1
            stack.append([ts + dur, e["name"], dur, 0.0])
        while stack:
            close(stack.pop())
    return calls, self_us


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--steps", type=int, default=1, help="steps in each trace (per-step numbers)")
    ap.add_argument("--top", type=int, default=40)
    a = ap.parse_args()
    ca, sa = load(a.a)
    cb, sb = load(a.b)
    names = set(ca) | set(cb)
    rows = sorted(names, key=lambda n: -abs(sa[n] - sb[n]))
    n = a.steps
    print(f"{'op':48s} {'calls A':>8s} {'calls B':>8s} {'ms A':>8s} {'ms B':>8s} {'A-B':>8s}")
    for name in rows[: a.top]:
        print(f"{name[:48]:48s} {ca[name] / n:8.1f} {cb[name] / n:8.1f} {sa[name] / n / 1e3:8.2f} "
              f"{sb[name] / n / 1e3:8.2f} {(sa[name] - sb[name]) / n / 1e3:8.2f}")
    ta, tb = sum(sa.values()), sum(sb.values())
    print(f"{'total self time':48s} {sum(ca.values()) / n:8.1f} {sum(cb.values()) / n:8.1f} "
          f"{ta / n / 1e3:8.2f} {tb / n / 1e3:8.2f} {(ta - tb) / n / 1e3:8.2f}")


if __name__ == "__main__":
    main()
