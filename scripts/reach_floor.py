#!/usr/bin/env python3
"""How well ANY predictor can know, from the first part of a reach, where the human's hand will
end: the floor under eq. (7)'s early handover error on demonstrations made by `aip data demos`.

The simulated human's wrist follows the reach model of the toolbox (`aip_core::human`):

    x(t) = start (1 - s) + end s + arc_dir arc sin(pi s),   s = minimum-jerk(t / d)

with start, end, arc and the duration d drawn uniformly per repetition, plus marker noise. Given
d, x is linear in (start, end, arc), so the exact Bayesian posterior over the end point, knowing
the generator's own model, its ranges and its noise (far more than an Interaction Primitive
learned from 20 demonstrations knows), is computed per candidate duration in closed form and
mixed over the durations by their evidence. Two priors:

  gaussian   start, end, arc Gaussian with the uniform ranges' means and variances (the family
             an Interaction Primitive is: what a linear-Gaussian model of this data can reach)
  uniform    the generator's exact box (importance weights on the Gaussian posterior's samples)

Prints, per interaction and pooled, the median over demonstrations of the predicted end point's
error divided by the prior mean's (the same ratio `aip eval` reports for eq. 7, which measures
the robot's grasp frame after IK instead of the end point itself), per observed fraction.

usage: scripts/reach_floor.py [DEMOS_DIR] [--toolbox robots/toolbox.toml] [--noise 0.001]
       [--fractions 0.1,0.2,0.3,0.5,0.8] [--samples 4000]
needs: numpy (pip install numpy)
"""
import argparse
import glob
import os
import sys
import tomllib

import numpy as np


def min_jerk(tau):
    t = np.clip(tau, 0.0, 1.0)
    return t**3 * (10.0 - 15.0 * t + 6.0 * t * t)


def design(t, d, arc_dir):
    """Rows (sample, axis) by parameters (start xyz, end xyz, arc)."""
    s = min_jerk(t / d)
    bulge = np.sin(np.pi * s)
    h = np.zeros((len(t) * 3, 7))
    for j in range(3):
        h[j::3, j] = 1.0 - s
        h[j::3, 3 + j] = s
        h[j::3, 6] = bulge * arc_dir[j]
    return h


def posterior_end(t, w, model, noise, durations, uniform, rng, samples):
    """Posterior mean of the end point given wrist samples w (n x 3) at times t."""
    y = w.reshape(-1)
    mu, half, arc_dir = model
    var = half**2 / 3.0
    lo, hi = mu - half, mu + half
    log_z, means = [], []
    for d in durations:
        h = design(t, d, arc_dir)
        r = y - h @ mu
        lam = np.diag(1.0 / var) + h.T @ h / noise**2
        b = h.T @ r / noise**2
        chol = np.linalg.cholesky(lam)
        m = np.linalg.solve(lam, b)
        # log N(r | 0, H V Hᵀ + σ² I) up to terms equal for every duration
        ll = -0.5 * (r @ r / noise**2 - b @ m) - np.log(np.diag(chol)).sum()
        if not uniform:
            log_z.append(ll)
            means.append((mu + m)[3:6])
            continue
        z = rng.standard_normal((samples, 7))
        theta = mu + m + np.linalg.solve(chol.T, z.T).T
        inside = np.all((theta >= lo) & (theta <= hi), axis=1)
        # U / G on the samples: 0 outside the box, 1 / G inside (G's log density up to a constant)
        log_g = -0.5 * (((theta - mu) ** 2) / var).sum(axis=1)
        wt = np.zeros(samples)
        wt[inside] = np.exp(-log_g[inside])
        if wt.sum() == 0.0:
            continue
        log_z.append(ll + np.log(wt.mean()))
        means.append((wt[:, None] * theta[:, 3:6]).sum(axis=0) / wt.sum())
    log_z = np.array(log_z)
    p = np.exp(log_z - log_z.max())
    p /= p.sum()
    return (p[:, None] * np.array(means)).sum(axis=0)


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("demos", nargs="?", default=os.path.join(here, "..", "data", "demos"))
    ap.add_argument("--toolbox", default=os.path.join(here, "..", "robots", "toolbox.toml"))
    ap.add_argument("--noise", type=float, default=0.001, help="marker noise std (m), as `aip data demos --marker-noise`")
    ap.add_argument("--fractions", default="0.1,0.2,0.3,0.5,0.8")
    ap.add_argument("--samples", type=int, default=4000, help="importance samples per duration (uniform prior)")
    ap.add_argument("--durations", type=int, default=120, help="grid of durations over the generator's range")
    args = ap.parse_args()
    fractions = [float(f) for f in args.fractions.split(",")]
    with open(args.toolbox, "rb") as f:
        types = tomllib.load(f).get("types", {})
    rng = np.random.default_rng(0)
    pooled = {k: {f: [] for f in fractions} for k in ("gaussian", "uniform")}
    print("| interaction | prior | " + " | ".join(f"{int(round(f * 100))} %" for f in fractions) + " | demos |")
    print("|---|---|" + "---|" * len(fractions) + "---|")
    for d in sorted(glob.glob(os.path.join(args.demos, "*"))):
        name = os.path.basename(d)
        if not os.path.isdir(d):
            continue
        if name not in types or "reach" not in types[name]:
            sys.exit(f"{args.toolbox}: no [types.{name}.reach] for the demonstrations in {d}")
        r = types[name]["reach"]
        mu = np.array(r["start"] + r["end"] + [r["arc"]], float)
        half = np.array(r["start_spread"] + r["end_spread"] + [abs(r["arc"]) * r["arc_spread"]], float)
        arc_dir = np.array(r["arc_dir"], float)
        arc_dir = arc_dir / np.linalg.norm(arc_dir)
        spread = r["duration"] * r["duration_spread"]
        durations = np.linspace(r["duration"] - spread, r["duration"] + spread, args.durations)
        files = sorted(glob.glob(os.path.join(d, "*.csv")))
        for kind in ("gaussian", "uniform"):
            ratios = {f: [] for f in fractions}
            for path in files:
                with open(path) as fh:
                    header = fh.readline().strip().split(",")
                data = np.loadtxt(path, delimiter=",", skiprows=1)
                cols = [header.index(c) for c in ("wrist_x", "wrist_y", "wrist_z")]
                t = data[:, 0] - data[0, 0]
                w = data[:, cols]
                end = w[-1]
                prior_error = np.linalg.norm(end - mu[3:6])
                for f in fractions:
                    seen = t <= f * t[-1] + 1e-9
                    e = posterior_end(t[seen], w[seen], (mu, half, arc_dir), args.noise, durations, kind == "uniform", rng, args.samples)
                    ratios[f].append(np.linalg.norm(e - end) / prior_error)
            for f in fractions:
                pooled[kind][f] += ratios[f]
            print(f"| {name} | {kind} | " + " | ".join(f"{np.median(ratios[f]):.2f}" for f in fractions) + f" | {len(files)} |")
    for kind in ("gaussian", "uniform"):
        n = len(pooled[kind][fractions[0]])
        print(f"| all | {kind} | " + " | ".join(f"{np.median(pooled[kind][f]):.2f}" for f in fractions) + f" | {n} |")


if __name__ == "__main__":
    main()
