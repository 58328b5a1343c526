#!/usr/bin/env python3
"""The depth stage against Open3D on the same cloud, one core, in one run.

Usage: scripts/depth_compare.py STAIRSENSE_BIN DUMP [--planes 6]

`stairsense bench depth` times our whole depth stage (cloud, normals, up,
segmentation, levels, stair model) on the dump's TOF frames and writes the
first frame's cloud; Open3D then estimates normals (30 nearest neighbours)
and segments planes by RANSAC (15 mm, 3 points, 500 iterations) one after
the other on those very points. Both are pinned to one thread. Open3D comes
from PyPI (`pip install open3d`); it is not part of CI (400 MB).
"""
import json
import os
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def main() -> int:
    if len(sys.argv) < 3:
        print(__doc__)
        return 2
    binary, dump = sys.argv[1], sys.argv[2]
    planes = int(sys.argv[sys.argv.index("--planes") + 1]) if "--planes" in sys.argv else 6
    import open3d as o3d

    with tempfile.TemporaryDirectory() as tmp:
        npy = os.path.join(tmp, "cloud.npy")
        out = subprocess.run(
            ["taskset", "-c", "0", binary, "bench", "depth", dump, "--iterations", "5", "--export-cloud", npy, "--json"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        ours = json.loads(out)
        pts = np.load(npy).astype(np.float64)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    runs = []
    for _ in range(3):
        p = o3d.geometry.PointCloud(pcd)
        t0 = time.perf_counter()
        p.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=30))
        t1 = time.perf_counter()
        rest = p
        found = 0
        for _ in range(planes):
            if len(rest.points) < 1000:
                break
            _, inliers = rest.segment_plane(distance_threshold=15.0, ransac_n=3, num_iterations=500)
            rest = rest.select_by_index(inliers, invert=True)
            found += 1
        t2 = time.perf_counter()
        runs.append(((t1 - t0) * 1e3, (t2 - t1) * 1e3, found))
    normals_ms = min(r[0] for r in runs)
    planes_ms = min(r[1] for r in runs)
    o3d_ms = normals_ms + planes_ms
    print(f"cloud: {len(pts)} points (TOF frame 0 of {os.path.basename(dump)})")
    print(
        f"stairsense depth stage: {ours['total_ms']:.2f} ms/frame (best {ours['min_ms']:.2f}; "
        f"normals {ours['normals_ms']:.2f}, segmentation {ours['segment_ms']:.2f}, levels {ours['levels_ms']:.2f}, "
        f"model {ours['model_ms']:.2f})"
    )
    print(
        f"Open3D {o3d.__version__}: normals {normals_ms:.1f} ms + {runs[0][2]} RANSAC planes {planes_ms:.1f} ms "
        f"= {o3d_ms:.1f} ms (best of 3)"
    )
    print(f"ratio Open3D / stairsense (whole stage, mean): {o3d_ms / ours['total_ms']:.1f}x")
    print(
        f"ratio Open3D normals / stairsense normals: {normals_ms / max(ours['normals_ms'], 1e-6):.1f}x; "
        f"Open3D planes / stairsense segmentation: {planes_ms / max(ours['segment_ms'], 1e-6):.1f}x"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
