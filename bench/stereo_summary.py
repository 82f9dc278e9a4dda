#!/usr/bin/env python3
"""Summary table of bench/stereo.sh: OUT PEERS (comma list) -> OUT/summary.md."""
import json, sys
out, peers = sys.argv[1], sys.argv[2].split(",")
def summary(rows):
    r = [x for x in rows if "nonocc" in x.get("scores", {})]
    mean = lambda f: sum(f(x) for x in r) / len(r)
    cpu = sum(x["timing_s"].get("cpu1", float("nan")) for x in r)
    return dict(n=len(r), b2=mean(lambda x: x["scores"]["nonocc"]["bad2"]),
                b2f=mean(lambda x: x["scores"]["filled"]["nonocc"]["bad2"]),
                b1=mean(lambda x: x["scores"]["nonocc"]["bad1"]),
                all2=mean(lambda x: x["scores"]["all"]["bad2"]), cpu=cpu,
                t1=sum(x["timing_s"]["1"] for x in r), t2=sum(x["timing_s"]["2"] for x in r))
peer_rows = json.load(open(out + "/peers.json"))["rows"]
rows = {}
for p in peers:
    pr = [dict(scores=x["scores"],
               timing_s={"1": x["timing"]["1"]["median_s"], "2": x["timing"]["2"]["median_s"],
                         "cpu1": x["timing"]["1"].get("cpu_median_s", float("nan"))})
          for x in peer_rows if x.get("method") == p]
    rows["OpenCV " + p] = summary(pr)
for m in ("sgm", "sgm-nofill"):
    rows["roverloc " + m] = summary(json.load(open("%s/%s.json" % (out, m))))
lines = ["| method | pairs | noc bad-1 | noc bad-2 | all bad-2 | noc bad-2 filled | sum t1 s | sum t2 s | sum cpu1 s |",
         "|---|---|---|---|---|---|---|---|---|"]
for k, s in rows.items():
    lines.append("| %s | %d | %.2f | %.2f | %.2f | %.2f | %.3f | %.3f | %.3f |" % (
        k, s["n"], s["b1"], s["b2"], s["all2"], s["b2f"], s["t1"], s["t2"], s["cpu"]))
ref = rows["OpenCV " + peers[0]]
for m in ("sgm", "sgm-nofill"):
    s = rows["roverloc " + m]
    lines.append("")
    lines.append("roverloc %s / OpenCV %s: noc bad-2 %.2fx, filled %.2fx, cpu1 %.2fx" % (
        m, peers[0], s["b2"] / ref["b2"], s["b2f"] / ref["b2f"], s["cpu"] / ref["cpu"]))
open(out + "/summary.md", "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
