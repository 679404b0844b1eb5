#!/usr/bin/env python3
"""How far a linear map from the human's final wrist position to the robot's final joints can
predict the handover posture: the floor under eq. (7)'s error once the whole reach is seen.

An Interaction Primitive is a Gaussian over the human's and the robot's weights together, so
its conditional mean (eq. 7) of the robot's final joints is linear (affine) in what it observes
of the human. Our demonstrations' robot posture is IK of the grasp frame to the wrist's end, a
nonlinear function of it; over a wide handover range no affine map fits it well, and no amount of
the movement seen helps. This script measures that floor directly, leave-one-out over the
demonstrations' end points, by the grasp frame's distance (pybullet's forward kinematics on our
URDF, an independent implementation) between the predicted and the demonstrated final joints:

  affine     q = A [x; 1]             (what eq. 7 can at best do with the end observed)
  quadratic  q = A [x; x x^T; 1]      (how much of the floor is the curvature)
  local M    M affine maps on k-means clusters of the end points, blended by a Gaussian
             responsibility (a mixture of Interaction Primitives in miniature, Ewerton et al.
             2015)

usage: scripts/linear_floor.py DEMOS_DIR [--urdf robots/lwr4_hand.urdf] [--mixtures 2,3,4]
       (DEMOS_DIR/<interaction>/demo_NNN.csv as `aip data demos` writes them)
needs: numpy, pybullet (pip install numpy pybullet==3.2.7)
"""
import argparse
import glob
import os
import sys

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("demos")
    ap.add_argument("--urdf", default=os.path.join(os.path.dirname(__file__), "..", "robots", "lwr4_hand.urdf"))
    ap.add_argument("--link", default="grasp_frame")
    ap.add_argument("--mixtures", default="2,3,4")
    args = ap.parse_args()
    import pybullet as p

    p.connect(p.DIRECT)
    body = p.loadURDF(args.urdf, useFixedBase=True)
    info = [p.getJointInfo(body, j) for j in range(p.getNumJoints(body))]
    joint = {i[1].decode(): i[0] for i in info}
    link = {i[12].decode(): i[0] for i in info}
    if args.link not in link:
        sys.exit(f"{args.urdf}: no link {args.link!r}")

    def fk(names, q):
        for n, v in zip(names, q):
            p.resetJointState(body, joint[n], v)
        return np.array(p.getLinkState(body, link[args.link], computeForwardKinematics=True)[4])

    dirs = sorted(d for d in glob.glob(os.path.join(args.demos, "*")) if os.path.isdir(d))
    if not dirs:
        sys.exit(f"{args.demos}: no interaction folders")
    print("| interaction | demos | end range x, y, z (cm) | model | median (cm) | p90 (cm) |")
    print("|---|---|---|---|---|---|")
    for d in dirs:
        files = sorted(glob.glob(os.path.join(d, "*.csv")))
        header = open(files[0]).readline().strip().split(",")
        human = [i for i, h in enumerate(header) if h.startswith("wrist_")]
        robot = [i for i, h in enumerate(header) if h in joint]
        if len(human) != 3 or not robot:
            sys.exit(f"{files[0]}: expected wrist_x,wrist_y,wrist_z and joints of {args.urdf}, got {header}")
        names = [header[i] for i in robot]
        ends = [np.loadtxt(f, delimiter=",", skiprows=1)[-1] for f in files]
        X = np.array([e[human] for e in ends])
        Q = np.array([e[robot] for e in ends])
        rng = np.round(100 * (X.max(0) - X.min(0)), 1)
        models = [("affine", 1, False), ("quadratic", 1, True)] + [
            (f"local, M = {m}", m, False) for m in map(int, args.mixtures.split(",")) if m > 1
        ]
        for name, m, quad in models:
            errs = [np.linalg.norm(fk(names, predict(X, Q, i, m, quad)) - fk(names, Q[i])) for i in range(len(X))]
            print(f"| {os.path.basename(d)} | {len(X)} | {rng[0]}, {rng[1]}, {rng[2]} | {name} "
                  f"| {100 * np.median(errs):.2f} | {100 * np.percentile(errs, 90):.2f} |")


def features(x, centre, quad):
    f = [x]
    if quad:
        c = x - centre
        f.append([c[a] * c[b] for a in range(3) for b in range(a, 3)])
    f.append([1.0])
    return np.concatenate(f)


def fit(X, Q, centre, quad):
    F = np.array([features(x, centre, quad) for x in X])
    return np.linalg.solve(F.T @ F + 1e-6 * np.eye(F.shape[1]), F.T @ Q)


def predict(X, Q, held_out, m, quad):
    """Leave demonstration `held_out` out, fit on the rest, predict its final joints."""
    keep = np.arange(len(X)) != held_out
    Xt, Qt, x = X[keep], Q[keep], X[held_out]
    if m == 1:
        c = Xt.mean(0)
        return features(x, c, quad) @ fit(Xt, Qt, c, quad)
    centres, label = kmeans(Xt, m, np.random.default_rng(0))
    # responsibilities: a Gaussian of the clusters' pooled isotropic spread
    s2 = np.mean(((Xt - centres[label]) ** 2).sum(1)) / 3
    d = ((x - centres) ** 2).sum(1)
    r = np.exp(-(d - d.min()) / (2 * s2))
    r /= r.sum()
    # a cluster with too few end points to fit an affine map in 3-D does not vote
    votes = [k for k in range(m) if (label == k).sum() >= 4]
    out = sum((r[k] * (features(x, 0, False) @ fit(Xt[label == k], Qt[label == k], 0, False)) for k in votes), np.zeros(Q.shape[1]))
    return out / max(r[votes].sum(), 1e-12)


def kmeans(X, m, rng, iters=50):
    c = X[rng.choice(len(X), m, replace=False)]
    for _ in range(iters):
        label = np.argmin(((X[:, None] - c[None]) ** 2).sum(-1), 1)
        c = np.array([X[label == k].mean(0) if (label == k).any() else c[k] for k in range(m)])
    return c, label


if __name__ == "__main__":
    main()
