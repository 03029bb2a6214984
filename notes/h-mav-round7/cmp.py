# ruff: noqa  (a throw-away diagnostic of round 7)
# compare replica sweep files against the gain-10 baseline (b10) over the seeds both have
import sys, json, math


def load(fs):
    out = {}
    for f in fs.split("+"):
        for l in open(f"/tmp/hmav7/{f}.txt"):
            if l.startswith("{"):
                r = json.loads(l)
                out[r["seed"]] = (
                    r["E_over_oracle_ticks"],
                    r["E_over_oracle_late"],
                    r["close_pairs"],
                )
    return out


base = load("b10")
for name in sys.argv[1:]:
    new = load(name)
    seeds = sorted(set(new) & set(base))
    g = lambda d, i: math.exp(sum(math.log(d[s][i]) for s in seeds) / len(seeds))
    pairs = lambda d: sum(d[s][2] for s in seeds) / len(seeds)
    print(
        f"{name}: n={len(seeds)} seeds {seeds[0]}-{seeds[-1]}: ticks {g(new, 0):.2f} late {g(new, 1):.2f} pairs {pairs(new):.3f} | b10 ticks {g(base, 0):.2f} late {g(base, 1):.2f} pairs {pairs(base):.3f}"
    )
