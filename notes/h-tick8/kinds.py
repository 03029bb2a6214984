import collections
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from replaybench import load_log

from swarmd.inputs import Received

data = load_log(sys.argv[1])

c = collections.Counter()
core = data["log"].build_core()
eff_kinds = collections.Counter()
for item in data["inputs"]:
    eff = core.feed(item)
    if type(item) is Received:
        parts = item.key.split("/")
        k = (item.via, "/".join(p if i != 3 else "*" for i, p in enumerate(parts[2:], 2)))
        c[k] += 1
        eff_kinds[(k, tuple(type(e).__name__ for e in eff))] += 1
    else:
        c[type(item).__name__] += 1
for k, v in c.most_common():
    print(v, k)
print()
for k, v in eff_kinds.most_common(12):
    print(v, k)
