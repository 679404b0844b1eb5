#!/usr/bin/env python3
"""`aip robot fk` against pybullet's forward kinematics, an independent implementation.

On our URDF (robots/lwr4_hand.urdf) and on a third-party 7-DoF URDF we did not write: the KUKA
iiwa bundled with pybullet (pybullet_data/kuka_iiwa/model.urdf, whose meshes aip does not read:
it must still give kinematics, with warnings). Random joint positions within the limits.

usage: fk_vs_pybullet.py AIP_BINARY REPO_ROOT   (prints 'N passed, M failed'; exit 1 on failure)
"""
import json
import os
import random
import subprocess
import sys

import pybullet as p
import pybullet_data

aip, root = sys.argv[1], sys.argv[2]
random.seed(7)
passed = failed = 0


def check(urdf, links, trials):
    global passed, failed
    cid = p.connect(p.DIRECT)
    body = p.loadURDF(urdf, useFixedBase=True, physicsClientId=cid)
    n = p.getNumJoints(body, physicsClientId=cid)
    info = [p.getJointInfo(body, j, physicsClientId=cid) for j in range(n)]
    link_index = {i[12].decode(): i[0] for i in info}
    for link in links:
        # movable joints on the path to the link, root first, as `aip robot joints` lists them
        out = subprocess.run([aip, "robot", "joints", "--urdf", urdf, "--link", link], capture_output=True, text=True, check=True)
        names = [l.split()[0] for l in out.stdout.strip().splitlines()[1:]]
        by_name = {i[1].decode(): i for i in info}
        for _ in range(trials):
            q = []
            for nm in names:
                ji = by_name[nm]
                lo, hi = ji[8], ji[9]
                if hi < lo:  # continuous
                    lo, hi = -3.0, 3.0
                q.append(random.uniform(lo, hi))
            for j in range(n):
                p.resetJointState(body, j, 0.0, physicsClientId=cid)
            for nm, v in zip(names, q):
                p.resetJointState(body, by_name[nm][0], v, physicsClientId=cid)
            st = p.getLinkState(body, link_index[link], computeForwardKinematics=True, physicsClientId=cid)
            pos, orn = st[4], st[5]  # URDF link frame (not the inertial frame)
            res = subprocess.run([aip, "robot", "fk", "--urdf", urdf, "--link", link, "--q", " ".join(repr(v) for v in q), "--json"],
                                 capture_output=True, text=True)
            if res.returncode != 0:
                print(f"FAIL {os.path.basename(urdf)} {link}: aip exited {res.returncode}: {res.stderr}")
                failed += 1
                continue
            ours = json.loads(res.stdout)
            dp = max(abs(a - b) for a, b in zip(ours["position"], pos))
            # compare rotation matrices (pybullet computes in single precision: ~1e-7)
            dr = max(abs(a - b) for a, b in zip(p.getMatrixFromQuaternion(ours["quaternion"]), p.getMatrixFromQuaternion(orn)))
            if dp < 1e-6 and dr < 1e-6:
                passed += 1
            else:
                failed += 1
                print(f"FAIL {os.path.basename(urdf)} {link} q={q}: position diff {dp:.3g} m, rotation matrix diff {dr:.3g}")
    p.disconnect(cid)
    return res.stderr


check(os.path.join(root, "robots/lwr4_hand.urdf"), ["link7", "grasp_frame", "index_distal", "thumb_distal"], 15)
iiwa = os.path.join(pybullet_data.getDataPath(), "kuka_iiwa/model.urdf")
stderr = check(iiwa, ["lbr_iiwa_link_7", "lbr_iiwa_link_4"], 15)
if "mesh" in stderr and "not loaded" in stderr:
    passed += 1
else:
    failed += 1
    print("FAIL: aip gave no mesh warning for the iiwa URDF:", stderr)
sys.stdout.flush()
print(f"\nfk_vs_pybullet: {passed} passed, {failed} failed")
sys.exit(1 if failed else 0)
