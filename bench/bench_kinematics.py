"""IK + velocity factors for 1e6 points of the prototype's cube (target: under 1 s).

    python bench/bench_kinematics.py
"""
import time

import numpy as np

from orthoglide_cam import Machine
from orthoglide_cam.kinematics import orthoglide as kin


def main(n=1_000_000, repeats=5):
    m = Machine.default()
    rng = np.random.default_rng(0)
    P = m.cube_min + rng.random((n, 3)) * (m.cube_max - m.cube_min)
    kin.velocity_factors(P[:1000], m.kinematics.leg_length_mm)
    best = {}
    for name, fn in [("ik", lambda: kin.ik(P, m.kinematics.leg_length_mm)),
                     ("velocity_factors", lambda: kin.velocity_factors(P, m.kinematics.leg_length_mm)),
                     ("ik + psi", lambda: (kin.ik(P, m.kinematics.leg_length_mm), kin.velocity_factors(P, m.kinematics.leg_length_mm))),
                     ("numpy batched SVD of J (for comparison)",
                      lambda: np.linalg.svd(kin.jacobian(P, m.kinematics.leg_length_mm), compute_uv=False))]:
        ts = []
        for _ in range(repeats if "SVD" not in name else 1):
            t = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t)
        best[name] = min(ts)
        print(f"{name:45s} {min(ts):7.3f} s  for {n:,} points")
    print(f"ratio SVD / closed form: {best['numpy batched SVD of J (for comparison)'] / best['velocity_factors']:.1f}x")


if __name__ == "__main__":
    main()
