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

Prints, per interaction and pooled, per observed fraction:
  - the median over demonstrations of the predicted end point's error divided by the prior
    mean's (the same ratio `aip eval` reports for eq. 7, which measures the robot's grasp frame
    after IK instead of the end point itself), the interaction known;
  - the recognition floor: how often the demonstration's own interaction has the largest
    evidence (durations marginalised, equal prior odds), the Bayes classifier of eq. (4)-(6)'s
    task under the generator's own model (what `aip eval`'s recognition accuracy is bounded by).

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
    """Log evidence of wrist samples w (n x 3) at times t under one interaction's generator
    (durations uniform over the grid; terms equal for every interaction dropped), and the
    posterior mean of the end point."""
    y = w.reshape(-1)
    mu, half, arc_dir = model
    var = half**2 / 3.0
    lo, hi = mu - half, mu + half
    # the prior's own normalisation, which differs between interactions: log |V|^-1/2 for the
    # Gaussian, log 1/volume for the box (whose importance weights below are relative to the
    # Gaussian without its normaliser, so the Gaussian's |V| cancels)
    log_norm = -np.log(2.0 * half).sum() if uniform else -0.5 * np.log(var).sum()
    log_z, means = [], []
    for d in durations:
        h = design(t, d, arc_dir)
        r = y - h @ mu
        lam = np.diag(1.0 / var) + h.T @ h / noise**2
        b = h.T @ r / noise**2
        chol = np.linalg.cholesky(lam)
        m = np.linalg.solve(lam, b)
        # log N(r | 0, H V Hᵀ + σ² I) up to terms equal for every duration and interaction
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
    if not log_z:
        return -np.inf, mu[3:6]
    log_z = np.array(log_z)
    top = log_z.max()
    p = np.exp(log_z - top)
    evidence = log_norm + top + np.log(p.sum() / len(durations))
    p /= p.sum()
    return evidence, (p[:, None] * np.array(means)).sum(axis=0)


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
    # every interaction's generator first: recognition weighs a demonstration under each
    models, demos = {}, {}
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
        models[name] = ((mu, half, arc_dir), durations)
        demos[name] = sorted(glob.glob(os.path.join(d, "*.csv")))
    kinds = ("gaussian", "uniform")
    ratios = {(n, k): {f: [] for f in fractions} for n in models for k in kinds}
    right = {(n, k): {f: [] for f in fractions} for n in models for k in kinds}
    for name, files in demos.items():
        mu = models[name][0][0]
        for path in files:
            with open(path) as fh:
                header = fh.readline().strip().split(",")
            data = np.loadtxt(path, delimiter=",", skiprows=1)
            cols = [header.index(c) for c in ("wrist_x", "wrist_y", "wrist_z")]
            t = data[:, 0] - data[0, 0]
            w = data[:, cols]
            end = w[-1]
            prior_error = np.linalg.norm(end - mu[3:6])
            for kind in kinds:
                for f in fractions:
                    seen = t <= f * t[-1] + 1e-9
                    scored = {
                        other: posterior_end(t[seen], w[seen], m, args.noise, durs, kind == "uniform", rng, args.samples)
                        for other, (m, durs) in models.items()
                    }
                    ratios[name, kind][f].append(np.linalg.norm(scored[name][1] - end) / prior_error)
                    # equal prior odds, as `aip eval`'s recognition
                    right[name, kind][f].append(max(scored, key=lambda o: scored[o][0]) == name)
    head = " | ".join(f"{int(round(f * 100))} %" for f in fractions)
    for title, table, stat in (
        ("end point: median error / the prior mean's", ratios, np.median),
        ("recognition: fraction of demonstrations whose own interaction has the largest evidence", right, np.mean),
    ):
        print(f"\n{title}\n")
        print(f"| interaction | prior | {head} | demos |")
        print("|---|---|" + "---|" * len(fractions) + "---|")
        for kind in kinds:
            for name in models:
                print(f"| {name} | {kind} | " + " | ".join(f"{stat(table[name, kind][f]):.2f}" for f in fractions) + f" | {len(demos[name])} |")
        for kind in kinds:
            pooled = {f: sum((table[n, kind][f] for n in models), []) for f in fractions}
            print(f"| all | {kind} | " + " | ".join(f"{stat(pooled[f]):.2f}" for f in fractions) + f" | {len(pooled[fractions[0]])} |")


if __name__ == "__main__":
    main()
