import collections
import re
import sys
from pathlib import Path

incl = collections.Counter()
selfc = collections.Counter()
threads = collections.Counter()
total = 0
match = sys.argv[2] if len(sys.argv) > 2 else None
for f in sys.argv[1].split(","):
    for line in Path(f).read_text().splitlines():
        line = line.rstrip()
        if not line:
            continue
        stack, n = line.rsplit(" ", 1)
        n = int(n)
        frames = stack.split(";")
        thread = frames[0]
        threads[thread] += n
        if match and match not in thread:
            continue
        total += n
        seen = set()
        for fr in frames[1:]:
            name = re.sub(
                r" \(.*?:\d+\)", lambda m: " (" + m.group(0).split("/")[-1].split(":")[0], fr
            )
            name = fr.split(" (")[0] + " (" + fr.split("(")[-1].split("/")[-1].split(":")[0]
            if name not in seen:
                incl[name] += n
                seen.add(name)
        selfc[
            frames[-1].split(" (")[0]
            + " ("
            + frames[-1].split("(")[-1].split("/")[-1].split(":")[0]
        ] += n
print("threads:", threads.most_common(20))
print("total samples", total)
for k, v in incl.most_common(int(sys.argv[3]) if len(sys.argv) > 3 else 60):
    print(f"{100 * v / total:6.1f}% incl {100 * selfc[k] / total:5.1f}% self  {k}")
