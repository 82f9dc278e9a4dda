#!/usr/bin/env python3
"""SIFT (or, with --orb N, ORB) matching: OpenCV (SIFT + BFMatcher ratio 0.8 + findFundamentalMat FM_RANSAC 1.5 px)
versus `roverloc match` (SIFT, ratio 0.8, F by LO-RANSAC, Sampson 1.5 px) on the same image
pairs: `roverloc` is `--no-mutual` (the same ratio test as OpenCV, nothing more), `roverloc
+mutual` the CLI's default (ratio test and mutual check).

    /work/venv-geometry/bin/python bench/peers/sift_match.py \
        --roverloc target/release/roverloc --work /tmp/sift-bench [--json out.json]

With `--orb N` both sides use ORB with a budget of N features per image instead: OpenCV
`ORB_create(nfeatures=N)` + BFMatcher NORM_HAMMING with the same ratio test, and `roverloc
match --detector orb --max-features N` (OpenCV's ORB keypoints are level pixels times the
scale, roverloc's are pixel-centre aligned: they differ by up to 0.5·(s − 1) px, < 2 px).

Pairs: the MSL Navcam stereo pair (sol 1431, rectified PNGs and raw JPEGs), KITTI 06 frame 0
left/right and frame 0/5 left, and a synthetic pair with known correspondences: the MSL left
image and its copy warped by a homography (rotation 20 deg and scale 0.8 about the centre),
for which precision = fraction of verified matches within 2 px of H x1.

Coordinates: OpenCV reports upsampled-octave keypoints at k/2 for upsampled pixel k, which
is the original position + 0.25 px in the pixel-centre convention (roverloc reports k/2 - 1/4);
the OpenCV points are shifted by -0.25 px before the precision check (it changes little).
Times are wall-clock on this machine, SIFT of both images + matching + RANSAC, images
already decoded for OpenCV; roverloc's time is its `time_total_s` minus `time_read_s`.
"""
import argparse
import csv
import json
import math
import os
import subprocess
import time

import cv2
import numpy as np

# The shared data folder beside the repository (override with ROVERLOC_SHARED_DATA).
DATA = os.environ.get(
    "ROVERLOC_SHARED_DATA",
    os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "..", "shared", "data"),
)
PAIRS = [
    ("msl_ncam_sol1431 stereo (png)", f"{DATA}/stereo/msl_ncam_sol1431/left.png",
     f"{DATA}/stereo/msl_ncam_sol1431/right.png"),
    ("msl_navcam_sol1431_pair (jpeg)",
     f"{DATA}/vo/msl_navcam_sol1431_pair/NLB_524534514EDR_F0562034NCAM00280M_.jpeg",
     f"{DATA}/vo/msl_navcam_sol1431_pair/NRB_524534514EDR_F0562034NCAM00280M_.jpeg"),
    ("kitti06 f0 left/right", f"{DATA}/vo/kitti_06_f000-050/image_0/000000.png",
     f"{DATA}/vo/kitti_06_f000-050/image_1/000000.png"),
    ("kitti06 f0/f5 left", f"{DATA}/vo/kitti_06_f000-050/image_0/000000.png",
     f"{DATA}/vo/kitti_06_f000-050/image_0/000005.png"),
]


def warp_pair(work):
    """The MSL left image and its homography-warped copy; returns (path1, path2, H)."""
    src = f"{DATA}/stereo/msl_ncam_sol1431/left.png"
    img = cv2.imread(src, cv2.IMREAD_GRAYSCALE)
    h, w = img.shape
    c = ((w - 1) / 2.0, (h - 1) / 2.0)
    a, s = math.radians(20.0), 0.8
    R = np.array([[s * math.cos(a), -s * math.sin(a)], [s * math.sin(a), s * math.cos(a)]])
    H = np.eye(3)
    H[:2, :2] = R
    H[:2, 2] = np.array(c) - R @ np.array(c)
    out = cv2.warpPerspective(img, H, (w, h), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    p2 = os.path.join(work, "msl_left_rot20_s08.png")
    cv2.imwrite(p2, out)
    return src, p2, H


def precision(x1, x2, H, tol=2.0):
    if H is None or len(x1) == 0:
        return None
    p = np.c_[x1, np.ones(len(x1))] @ H.T
    p = p[:, :2] / p[:, 2:3]
    return float(np.mean(np.linalg.norm(p - x2, axis=1) < tol))


def opencv_run(p1, p2, H, orb=0):
    i1 = cv2.imread(p1, cv2.IMREAD_GRAYSCALE)
    i2 = cv2.imread(p2, cv2.IMREAD_GRAYSCALE)
    t0 = time.perf_counter()
    det = cv2.ORB_create(nfeatures=orb) if orb else cv2.SIFT_create()
    k1, d1 = det.detectAndCompute(i1, None)
    k2, d2 = det.detectAndCompute(i2, None)
    t1 = time.perf_counter()
    knn = cv2.BFMatcher(cv2.NORM_HAMMING if orb else cv2.NORM_L2).knnMatch(d1, d2, k=2)
    good = [m[0] for m in knn if len(m) == 2 and m[0].distance < 0.8 * m[1].distance]
    t2 = time.perf_counter()
    shift = 0.0 if orb else 0.25
    x1 = np.float64([k1[m.queryIdx].pt for m in good]).reshape(-1, 2) - shift
    x2 = np.float64([k2[m.trainIdx].pt for m in good]).reshape(-1, 2) - shift
    verified, mask = 0, None
    if len(good) >= 8:
        F, mask = cv2.findFundamentalMat(x1, x2, cv2.FM_RANSAC, 1.5, 0.99)
        if mask is not None:
            mask = mask.ravel().astype(bool)
            verified = int(mask.sum())
    t3 = time.perf_counter()
    prec = precision(x1[mask], x2[mask], H) if mask is not None else None
    return dict(features1=len(k1), features2=len(k2), putative=len(good), verified=verified,
                inlier_ratio=verified / max(len(good), 1), precision=prec,
                time_sift_s=t1 - t0, time_match_s=t2 - t1, time_ransac_s=t3 - t2,
                time_total_s=t3 - t0)


def roverloc_run(exe, p1, p2, H, work, tag, mutual, orb=0):
    out = os.path.join(work, f"{tag}.csv")
    cmd = [exe, "match", p1, p2, "--out", out, "--json"] + ([] if mutual else ["--no-mutual"])
    if orb:
        cmd += ["--detector", "orb", "--max-features", str(orb)]
    r = subprocess.run(cmd, capture_output=True, text=True, check=True)
    j = json.loads(r.stdout)
    with open(out) as f:
        rows = list(csv.DictReader(f))
    x1 = np.float64([[float(r["x1"]), float(r["y1"])] for r in rows]).reshape(-1, 2)
    x2 = np.float64([[float(r["x2"]), float(r["y2"])] for r in rows]).reshape(-1, 2)
    return dict(features1=j["features1"], features2=j["features2"], putative=j["putative"],
                verified=j["verified"], inlier_ratio=j["inlier_ratio"],
                precision=precision(x1, x2, H),
                time_sift_s=j["time_sift1_s"] + j["time_sift2_s"],
                time_match_s=j["time_match_s"], time_ransac_s=j["time_verify_s"],
                time_total_s=j["time_total_s"] - j["time_read_s"], command=" ".join(cmd))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--roverloc", default="target/release/roverloc")
    ap.add_argument("--work", default="/tmp/sift-bench")
    ap.add_argument("--json")
    ap.add_argument("--orb", type=int, default=0, help="ORB with this feature budget")
    a = ap.parse_args()
    os.makedirs(a.work, exist_ok=True)
    pairs = [(n, p1, p2, None) for n, p1, p2 in PAIRS]
    w1, w2, H = warp_pair(a.work)
    pairs.append(("msl left vs H(rot 20 deg, x0.8)", w1, w2, H))
    print(f"OpenCV {cv2.__version__}, {cv2.getNumThreads()} threads")
    print("| pair | impl | features | putative | verified | inlier ratio | precision (2 px) "
          f"| {'ORB' if a.orb else 'SIFT'} s | match s | RANSAC s | total s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    results = []
    for k, (name, p1, p2, Hk) in enumerate(pairs):
        for impl in ("opencv", "roverloc", "roverloc +mutual"):
            r = (opencv_run(p1, p2, Hk, a.orb) if impl == "opencv"
                 else roverloc_run(a.roverloc, p1, p2, Hk, a.work,
                                   f"pair{k}_" + ("mutual" if "+" in impl else "ratio"),
                                   mutual=impl != "roverloc", orb=a.orb))
            r.update(pair=name, impl=impl)
            results.append(r)
            prec = "-" if r["precision"] is None else f"{r['precision']:.4f}"
            print(f"| {name} | {impl} | {r['features1']}/{r['features2']} | {r['putative']} | "
                  f"{r['verified']} | {r['inlier_ratio']:.3f} | {prec} | {r['time_sift_s']:.2f} | "
                  f"{r['time_match_s']:.2f} | {r['time_ransac_s']:.3f} | {r['time_total_s']:.2f} |",
                  flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(results, f, indent=1)


if __name__ == "__main__":
    main()
