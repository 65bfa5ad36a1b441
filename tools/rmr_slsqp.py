#!/usr/bin/python3
"""Solves RMR frames exported by `cuffwatch-rmr --export-frames` the way the authors' Python RMR does, for cross-checking
and side-by-side timing (issue 6, must-show 4 and 5; docs/rmr.md, "Cross-check with SciPy").

Per frame, as baton-robotic-rehab's RMRsolver.py sets it up (seed-002a §2, anchors §1.3):
  scipy.optimize.minimize(method='SLSQP', options ftol=1e-6, maxiter=10000, eps=1e-8)
  objective      sum w_i x_i^2                        (analytic gradient 2 w x)
  acceleration   A_acc x - acc_lower >= 0 and acc_upper - A_acc x >= 0   (the equality band as two inequality
                 blocks, analytic Jacobians +-A_acc)
  GH stability   1 - (psi/psi_max)^2 >= 0, psi = acos(n.F/|F|), F = A_F x + F0   (their angle constraint; its
                 Jacobian by SLSQP's finite differences, step eps, as theirs)
  bounds         lower <= x <= upper
  warm start     the previous frame's solution (the first frame: activations 0.1, reserves 0, the authors' first
                 guess, clipped to the bounds)
  retry          a frame that fails is solved once more with the band widened to retry_band (0.005) around b
Frames our exporter marks refused (status != ok) are skipped, as they are not problems.

usage: /usr/bin/python3 tools/rmr_slsqp.py FRAMES.jsonl --out RESULTS.jsonl [--summary SUMMARY.json]
Writes one JSON object per frame (x, success, retry, nit, message, seconds, objective and ours) and prints a summary
(JSON): both solvers' convergence counts, total and median times, their ratio, and on the frames where both converged
on the same problem (both with the frame's band, or both with the retry band) the largest activation difference and
the frames beyond --agreement (1e-3) with SciPy's objective minus ours. --ftol, --maxiter, --eps change the authors'
settings (e.g. --ftol 1e-10 to see where SLSQP converges to when it is not stopped early).
"""
import argparse
import json
import math
import statistics
import sys
import time
import warnings

import numpy as np
from scipy.optimize import minimize


def band(b, delta):
    """The authors' addTolerance: [b(1-d), b(1+d)], sides swapped for b < 0, [-d, d] where |b| < d."""
    lo = np.where(b >= 0, b * (1 - delta), b * (1 + delta))
    hi = np.where(b >= 0, b * (1 + delta), b * (1 - delta))
    small = np.abs(b) < delta
    lo = np.where(small, -delta, lo)
    hi = np.where(small, delta, hi)
    return lo, hi


def bound(v, default):
    return default if v is None else v


def solve_frame(f, x0, args):
    A = np.array(f["A_acc"], dtype=float)
    w = np.array(f["weights"], dtype=float)
    lower = np.array([bound(v, -np.inf) for v in f["lower"]])
    upper = np.array([bound(v, np.inf) for v in f["upper"]])
    AF = np.array(f["A_F"], dtype=float)
    F0 = np.array(f["F0"], dtype=float)
    n = np.array(f["cone_axis"], dtype=float)
    psi_max = float(f["theta_max"])

    def objective(x):
        return float(np.dot(w, x * x))

    def gradient(x):
        return 2.0 * w * x

    def cone(x):
        F = AF @ x + F0
        norm = np.linalg.norm(F)
        psi = math.pi if norm == 0 else math.acos(max(-1.0, min(1.0, float(n @ F) / norm)))
        return 1.0 - (psi / psi_max) ** 2

    bounds = [(None if math.isinf(l) else l, None if math.isinf(u) else u) for l, u in zip(lower, upper)]
    x0 = np.clip(x0, lower, upper)

    def attempt(lo, hi):
        cons = [
            {"type": "ineq", "fun": lambda x: A @ x - lo, "jac": lambda x: A},
            {"type": "ineq", "fun": lambda x: hi - A @ x, "jac": lambda x: -A},
        ]
        if f["cone"]:
            cons.append({"type": "ineq", "fun": cone})
        return minimize(objective, x0, jac=gradient, bounds=bounds, constraints=cons, method="SLSQP",
                        options={"ftol": args.ftol, "maxiter": args.maxiter, "eps": args.eps})

    start = time.perf_counter()
    res = attempt(np.array(f["acc_lower"], dtype=float), np.array(f["acc_upper"], dtype=float))
    nit, retry = int(res.nit), False
    if not res.success and f.get("retry_band", 0) and f["retry_band"] > 0:
        retry = True
        first = res
        res = attempt(*band(np.array(f["b"], dtype=float), float(f["retry_band"])))
        nit += int(res.nit)
        if not res.success:
            res.message = f"{first.message}; retry band: {res.message}"
    seconds = time.perf_counter() - start
    return res, nit, retry, seconds


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("frames")
    p.add_argument("--out", required=True)
    p.add_argument("--summary")
    p.add_argument("--ftol", type=float, default=1e-6)      # the authors' RMRsolver.py
    p.add_argument("--maxiter", type=int, default=10000)    # ibid.
    p.add_argument("--eps", type=float, default=1e-8)       # ibid. (finite-difference step)
    p.add_argument("--agreement", type=float, default=1e-3)  # issue 6, must-show 4: frames beyond it are listed
    args = p.parse_args()
    # SLSQP clips a step outside the bounds back to them and says so on every such step; nothing to act on.
    warnings.filterwarnings("ignore", message="Values in x were outside bounds")

    try:
        lines = [json.loads(l) for l in open(args.frames) if l.strip()]
    except (OSError, ValueError) as e:
        print(f"rmr_slsqp.py: {args.frames}: {e}", file=sys.stderr)
        return 1

    x_prev = None
    seconds, ours_seconds = [], []
    counts = {"solved": 0, "solved_retry": 0, "failed": 0, "skipped": 0}
    ours_counts = {}
    both, max_diff, max_diff_frame, other_band, beyond = 0, 0.0, None, 0, []
    with open(args.out, "w") as out:
        for f in lines:
            ours = f["ours"]
            ours_counts[ours["outcome"]] = ours_counts.get(ours["outcome"], 0) + 1
            ours_converged = ours["outcome"] in ("solved", "solved_retry")
            if f["status"] != "ok":
                counts["skipped"] += 1
                out.write(json.dumps({"frame": f["frame"], "time": f["time"], "skipped": True, "status": f["status"]}) + "\n")
                continue
            ours_seconds.append(ours["solve_seconds"])
            nm = f["num_muscles"]
            if x_prev is None:
                x_prev = np.concatenate([np.full(nm, 0.1), np.zeros(len(f["columns"]) - nm)])
            res, nit, retry, s = solve_frame(f, x_prev, args)
            x_prev = np.asarray(res.x, dtype=float)
            seconds.append(s)
            counts["failed" if not res.success else "solved_retry" if retry else "solved"] += 1
            w = np.array(f["weights"], dtype=float)
            objective, ours_objective = float(w @ (x_prev * x_prev)), float(w @ np.square(ours["x"]))
            # Compared where both converged on the same problem: a frame one solver solved only with the retry band
            # is a different problem (its band is five times wider) and is counted apart.
            if res.success and ours_converged and retry != (ours["outcome"] == "solved_retry"):
                other_band += 1
            elif res.success and ours_converged:
                both += 1
                d = np.abs(x_prev[:nm] - np.array(ours["x"][:nm]))
                if d.max() > max_diff:
                    max_diff, max_diff_frame = float(d.max()), f["frame"]
                if d.max() > args.agreement:
                    beyond.append({"frame": f["frame"], "difference": float(d.max()), "objective_minus_ours": objective - ours_objective})
            out.write(json.dumps({"frame": f["frame"], "time": f["time"], "x": x_prev.tolist(), "success": bool(res.success),
                                  "retry": retry, "nit": nit, "message": str(res.message), "seconds": s,
                                  "objective": objective, "ours_objective": ours_objective}) + "\n")

    total, ours_total = sum(seconds), sum(ours_seconds)
    summary = {
        "frames": len(lines),
        "scipy": dict(counts, converged=counts["solved"] + counts["solved_retry"], total_seconds=total,
                      median_seconds=statistics.median(seconds) if seconds else 0.0),
        "ours": dict(outcomes=ours_counts, converged=ours_counts.get("solved", 0) + ours_counts.get("solved_retry", 0),
                     total_seconds=ours_total, median_seconds=statistics.median(ours_seconds) if ours_seconds else 0.0),
        "both_converged": both,
        "converged_with_different_bands": other_band,
        "max_activation_difference": max_diff,
        "max_activation_difference_frame": max_diff_frame,
        "agreement": args.agreement,
        "beyond_agreement": beyond,
        "time_ratio_scipy_to_ours": (total / ours_total) if ours_total > 0 else None,
        "median_time_ratio_scipy_to_ours": (statistics.median(seconds) / statistics.median(ours_seconds))
        if seconds and ours_seconds and statistics.median(ours_seconds) > 0 else None,
        "settings": {"method": "SLSQP", "ftol": args.ftol, "maxiter": args.maxiter, "eps": args.eps},
    }
    text = json.dumps(summary, indent=2)
    if args.summary:
        with open(args.summary, "w") as s:
            s.write(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
