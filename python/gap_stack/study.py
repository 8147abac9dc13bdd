"""Reading a gathered study (`gap-study gather` -> study.json, docs/study.md).

`dose_response(study, setting, x)` asks whether a policy's success in `setting` follows a
training diagnostic across every policy of the study (method x training seed): by default the
transition samples' share of the proprioception Adam step (`adam_proprio_hi_over_lo`), the
quantity GAP is meant to lower. Spearman's rank correlation, with a bootstrap interval over
policies. From a shell:

    python3 -m gap_stack.study docs/results/study-ablations/study.json --setting ood
"""

import argparse
import json
import random
import sys


def _ranks(v):
    """Average ranks (ties share their mean rank)."""
    order = sorted(range(len(v)), key=lambda i: v[i])
    r = [0.0] * len(v)
    i = 0
    while i < len(order):
        j = i
        while j + 1 < len(order) and v[order[j + 1]] == v[order[i]]:
            j += 1
        for k in range(i, j + 1):
            r[order[k]] = 0.5 * (i + j)
        i = j + 1
    return r


def _pearson(a, b):
    n = len(a)
    ma, mb = sum(a) / n, sum(b) / n
    va = sum((x - ma) ** 2 for x in a)
    vb = sum((y - mb) ** 2 for y in b)
    if va == 0 or vb == 0:
        return None
    return sum((x - ma) * (y - mb) for x, y in zip(a, b)) / (va * vb) ** 0.5


def spearman(a, b):
    """Spearman's rho of two equal-length sequences; None when either is constant."""
    return _pearson(_ranks(a), _ranks(b))


def policies(study, setting, x="adam_proprio_hi_over_lo"):
    """[(method, training seed index, x, success %)] for every policy that has both."""
    succ = {r["method"]: r["per_seed_percent"] for r in study["table"] if r["setting"] == setting}
    out = []
    for row in study.get("training", []):
        m = row["method"]
        xs = row.get(x, {}).get("per_seed", [])
        if m in succ and len(xs) == len(succ[m]):  # a seed without the diagnostic would misalign
            out += [(m, i, xs[i], succ[m][i]) for i in range(len(xs))]
    return out


def dose_response(study, setting, x="adam_proprio_hi_over_lo", samples=5000, seed=1):
    """Spearman's rho of success against `x` over the study's policies, and its 95% bootstrap
    interval (policies redrawn with replacement; draws where either side is constant are
    skipped). Deterministic for a given seed."""
    ps = policies(study, setting, x)
    xs = [p[2] for p in ps]
    ys = [p[3] for p in ps]
    rho = spearman(xs, ys) if len(ps) > 2 else None
    rng = random.Random(seed)
    draws = []
    for _ in range(samples if rho is not None else 0):
        idx = [rng.randrange(len(ps)) for _ in ps]
        r = spearman([xs[i] for i in idx], [ys[i] for i in idx])
        if r is not None:
            draws.append(r)
    draws.sort()
    ci = [draws[int(0.025 * (len(draws) - 1))], draws[int(0.975 * (len(draws) - 1))]] if draws else None
    return {"setting": setting, "x": x, "policies": len(ps), "spearman": rho, "ci95": ci,
            "methods": sorted({p[0] for p in ps})}


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python3 -m gap_stack.study",
                                 description="Does success follow a training diagnostic across a study's policies?")
    ap.add_argument("study_json")
    ap.add_argument("--setting", default="ood")
    ap.add_argument("--x", default="adam_proprio_hi_over_lo", help="a per-seed key of study.json's training rows")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    try:
        with open(a.study_json) as f:
            study = json.load(f)
    except (OSError, ValueError) as e:
        print("gap_stack.study: %s: %s" % (a.study_json, e), file=sys.stderr)
        return 2 if isinstance(e, OSError) else 1
    r = dose_response(study, a.setting, a.x)
    if a.json:
        print(json.dumps(r))
    elif r["spearman"] is None:
        print("%s: %d policies with %s and %s success: too few, or one side constant" % (a.study_json, r["policies"], a.x, a.setting))
    else:
        print("%s: %d policies (%d methods): Spearman rho of %s success against %s = %.2f, 95%% CI [%.2f, %.2f]"
              % (a.study_json, r["policies"], len(r["methods"]), a.setting, a.x, r["spearman"], r["ci95"][0], r["ci95"][1]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
