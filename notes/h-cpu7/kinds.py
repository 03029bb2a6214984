import collections
import re
import sys

sys.path.insert(0, str(__import__("pathlib").Path(__file__).parents[1] / "h-rx"))
from replaybench import load_log

d = load_log(sys.argv[1])
c = collections.Counter()
ticks = 0
for item in d["inputs"]:
    name = type(item).__name__
    if name == "Tick":
        ticks += 1
    key = getattr(item, "key", None)
    if key:
        k = re.sub(r"/a\d+", "/A", key)
        k = re.sub(r"/[0-9a-f]{8,}", "/H", k)
        c[name + " " + k] += 1
    else:
        c[name] += 1
for k, v in c.most_common(30):
    print(f"{v / ticks:7.2f}/tick {k}")
