#!/usr/bin/env python3
"""Compare `roverloc eval --json` with the shared scorer's --json on the trajectory files.

For every pair (GT, estimate, format) and alignment (raw / Sim(3) for the relative metrics)
both tools run; every number both report is compared (relative difference
|a - b| / |b|, absolute where the reference is below 1e-12), counts must be equal, and a pair
that one tool refuses must be refused by the other. Prints one row per metric with the
largest difference and the pair it came from; exits 1 if any difference exceeds --tol.
"""
import argparse
import json
import os
import subprocess
import sys

PAIRS = [
    # (gt, est, fmt, gt_fmt)
    ("evo_testdata/KITTI_00_gt.txt", "evo_testdata/KITTI_00_ORB.txt", "kitti", None),
    ("evo_testdata/KITTI_00_gt.txt", "evo_testdata/KITTI_00_SPTAM.txt", "kitti", None),
    ("kitti_gt_poses/00.txt", "evo_testdata/KITTI_00_ORB.txt", "kitti", None),
    ("kitti_gt_poses/09.txt", "kitti_odom_eval_results/example_0/09.txt", "kitti", None),
    ("kitti_gt_poses/09.txt", "kitti_odom_eval_results/example_1/09.txt", "kitti", None),
    ("kitti_gt_poses/10.txt", "kitti_odom_eval_results/example_0/10.txt", "kitti", None),
    ("kitti_gt_poses/10.txt", "kitti_odom_eval_results/example_1/10.txt", "kitti", None),
    ("evo_testdata/fr2_desk_groundtruth.txt", "evo_testdata/fr2_desk_ORB.txt", "tum", None),
    ("evo_testdata/freiburg1_xyz-groundtruth.txt", "evo_testdata/freiburg1_xyz-rgbdslam.txt", "tum", None),
    ("evo_testdata/V102_groundtruth.csv", "evo_testdata/V102.txt", "tum", "euroc"),
]


def ref_metrics(d):
    """score.py JSON -> {metric: value}"""
    m = {"poses": d["poses"], "gt_path_length_m": d["gt_path_length_m"]}
    for a in ("ate_se3", "ate_sim3"):
        for k in ("rmse_m", "mean_m", "median_m", "max_m", "scale"):
            m[f"{a}.{k}"] = d[a][k]
    for key, v in d["rpe"].items():
        if isinstance(v, dict):
            for k in ("trans_rmse_m", "trans_mean_m", "rot_rmse_deg", "rot_mean_deg", "pairs",
                      "trans_rmse_pct_of_delta"):
                m[f"rpe_{key}.{k}"] = v[k]
        else:
            m[f"rpe_{key}.skipped"] = v
    for dk in ("kitti_drift", "kitti_drift_short"):
        v = d.get(dk)
        if isinstance(v, dict):
            for k in ("t_err_pct", "r_err_deg_per_100m", "r_err_deg_per_m", "segments"):
                m[f"{dk}.{k}"] = v[k]
            for L, pl in v["per_length"].items():
                m[f"{dk}.per_length.t_err_pct"] = m.get(f"{dk}.per_length.t_err_pct", []) + [(L, pl["t_err_pct"])]
                m[f"{dk}.per_length.r_err_deg_per_100m"] = m.get(f"{dk}.per_length.r_err_deg_per_100m", []) + [(L, pl["r_err_deg_per_100m"])]
                m[f"{dk}.per_length.n"] = m.get(f"{dk}.per_length.n", []) + [(L, pl["n"])]
        else:
            m[f"{dk}.present"] = False
    return m


def ours_metrics(d):
    """roverloc eval JSON -> the same keys"""
    m = {"poses": d["poses"], "gt_path_length_m": d["gt_path_length_m"]}
    for a in ("ate_se3", "ate_sim3"):
        e = d[a]["error_m"]
        m[f"{a}.rmse_m"], m[f"{a}.mean_m"] = e["rmse"], e["mean"]
        m[f"{a}.median_m"], m[f"{a}.max_m"] = e["median"], e["max"]
        m[f"{a}.scale"] = d[a]["scale"]
    for r in d["rpe"]:
        key = f"{r['delta_m']:g}m"
        s = r["stats"]
        if s is not None:
            m[f"rpe_{key}.trans_rmse_m"] = s["trans_m"]["rmse"]
            m[f"rpe_{key}.trans_mean_m"] = s["trans_m"]["mean"]
            m[f"rpe_{key}.rot_rmse_deg"] = s["rot_deg"]["rmse"]
            m[f"rpe_{key}.rot_mean_deg"] = s["rot_deg"]["mean"]
            m[f"rpe_{key}.pairs"] = s["pairs"]
            m[f"rpe_{key}.trans_rmse_pct_of_delta"] = s["trans_rmse_pct_of_delta"]
        else:
            m[f"rpe_{key}.skipped"] = r["skipped"]
    for dk in ("kitti_drift", "kitti_drift_short"):
        v = d.get(dk)
        if isinstance(v, dict):
            for k in ("t_err_pct", "r_err_deg_per_100m", "r_err_deg_per_m", "segments"):
                m[f"{dk}.{k}"] = v[k]
            for L in sorted(v["per_length"], key=float):
                pl = v["per_length"][L]
                L = str(int(float(L)))
                m[f"{dk}.per_length.t_err_pct"] = m.get(f"{dk}.per_length.t_err_pct", []) + [(L, pl["t_err_pct"])]
                m[f"{dk}.per_length.r_err_deg_per_100m"] = m.get(f"{dk}.per_length.r_err_deg_per_100m", []) + [(L, pl["r_err_deg_per_100m"])]
                m[f"{dk}.per_length.n"] = m.get(f"{dk}.per_length.n", []) + [(L, pl["n"])]
        else:
            m[f"{dk}.present"] = False
    return m


def rel(a, b):
    if isinstance(a, str) or isinstance(b, str) or isinstance(a, bool) or isinstance(b, bool):
        return 0.0 if (a == b or (isinstance(a, str) and isinstance(b, str))) else float("inf")
    if isinstance(a, int) and isinstance(b, int):
        return 0.0 if a == b else float("inf")
    if abs(b) < 1e-12:
        return abs(a - b)
    return abs(a - b) / abs(b)


def compare(ref, ours):
    out = {}
    for k in sorted(set(ref) | set(ours)):
        if k not in ref or k not in ours:
            out[k] = float("inf")
            continue
        a, b = ours[k], ref[k]
        if isinstance(b, list):
            if [x[0] for x in a] != [x[0] for x in b]:
                out[k] = float("inf")
            else:
                out[k] = max(rel(x[1], y[1]) for x, y in zip(a, b))
        else:
            out[k] = rel(a, b)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--bin", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--score", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--tol", type=float, default=1e-6)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    worst = {}
    rows = []
    for gt, est, fmt, gt_fmt in PAIRS:
        for align in ("se3", "sim3"):
            name = f"{os.path.basename(gt)} vs {est.split('/')[-2] if 'example' in est else ''}{os.path.basename(est)} [{align}]"
            tag = f"{gt}__{est}__{align}".replace("/", "_")
            rj, oj = os.path.join(a.out, tag + ".ref.json"), os.path.join(a.out, tag + ".ours.json")
            cmd_ref = [a.score, os.path.join(a.data, gt), os.path.join(a.data, est), "--fmt", fmt, "--json", rj]
            cmd_ours = [a.bin, "eval", "--gt", os.path.join(a.data, gt), "--est", os.path.join(a.data, est),
                        "--format", fmt, "--out", oj, "--json"]
            if gt_fmt:
                cmd_ref += ["--gt-fmt", gt_fmt]
                cmd_ours += ["--gt-format", gt_fmt]
            if align == "sim3":
                cmd_ref.append("--scale-align")
                cmd_ours += ["--align", "sim3"]
            pr = subprocess.run(cmd_ref, capture_output=True, text=True)
            po = subprocess.run(cmd_ours, capture_output=True, text=True)
            if pr.returncode != 0 or po.returncode != 0:
                both = pr.returncode != 0 and po.returncode != 0
                msg_r = (pr.stdout + pr.stderr).strip().splitlines()[-1:] or [""]
                msg_o = (po.stdout + po.stderr).strip().splitlines()[-1:] or [""]
                rows.append(f"{name}: {'both refuse' if both else 'MISMATCH'} | evo: {msg_r[0]} | roverloc: {msg_o[0]}")
                if not both:
                    worst["refusal"] = (float("inf"), name)
                continue
            d = compare(ref_metrics(json.load(open(rj))), ours_metrics(json.load(open(oj))))
            mx = max(d.values())
            rows.append(f"{name}: {len(d)} numbers, max rel diff {mx:.2e}")
            for k, v in d.items():
                group = k.split(".", 1)
                key = (group[0].split("_")[0] + "_" + group[0].split("_")[1] if group[0].startswith("rpe_") else group[0]) + "." + group[1] if len(group) > 1 else k
                if key not in worst or v > worst[key][0]:
                    worst[key] = (v, name)
    print("per pair:")
    for r in rows:
        print("  " + r)
    print(f"\n{'metric':<46} {'max rel diff':>12}  worst pair")
    for k in sorted(worst):
        v, n = worst[k]
        print(f"{k:<46} {v:>12.2e}  {n}")
    bad = [k for k, (v, _) in worst.items() if v > a.tol]
    print(f"\nlargest difference over all metrics: {max(v for v, _ in worst.values()):.2e} (tolerance {a.tol:g}); "
          f"{'ALL EQUAL within tolerance' if not bad else 'EXCEEDING: ' + ', '.join(bad)}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
