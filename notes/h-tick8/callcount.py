import collections
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from replaybench import load_log

from swarmd.inputs import Received

data = load_log(sys.argv[1])

core = data["log"].build_core()
counts = collections.Counter()
n = 0


def prof(frame, event, arg):
    if event == "call":
        counts[(frame.f_code.co_filename.split("/")[-1], frame.f_code.co_name)] += 1
    elif event == "c_call":
        counts[("C", getattr(arg, "__qualname__", str(arg)))] += 1


kind = sys.argv[2]
for item in data["inputs"]:
    if type(item) is Received and item.key.endswith(kind):
        n += 1
        sys.setprofile(prof)
        core.feed(item)
        sys.setprofile(None)
    else:
        core.feed(item)
tot = sum(counts.values())
print(n, "messages; calls per message", tot / n)
for k, v in counts.most_common(60):
    print(f"{v / n:6.2f} {k}")
