# ruff: noqa  (a measurement script kept with its note, not part of the package)
import glob, json, sys

d = sys.argv[1]
agent = sys.argv[2]
target = float(sys.argv[3])
bench = [json.loads(l) for f in glob.glob(f"{d}/bench-*.jsonl") for l in open(f) if l.strip()]
B = {r["e"]: r for r in bench if r["s"] == "bench"}
for e, b in B.items():
    if abs(b["phi"].get(agent, 0) - target) < 0.3:
        print(e, b["phi"][agent], b["written"][agent])
        recs = [
            json.loads(l)
            for f in glob.glob(f"{d}/daemon-{agent}-*.jsonl")
            for l in open(f)
            if l.strip()
        ]
        t = b["t_pub"]
        for r in recs:
            if -20e6 < r["t"] - t < target * 1e6 + 20e6:
                r2 = {k: v for k, v in r.items() if k not in ("t", "payload")}
                print("  %8.1f" % ((r["t"] - t) / 1e6), r2)
