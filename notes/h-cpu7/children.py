import collections
import sys
from pathlib import Path

target = sys.argv[2]
files = sys.argv[1].split(",")
kids = collections.Counter()
tot = 0
allmain = 0
for f in files:
    for line in Path(f).read_text().splitlines():
        line = line.rstrip()
        if not line or "MainThread" not in line:
            continue
        stack, n = line.rsplit(" ", 1)
        n = int(n)
        allmain += n
        fr = [x.split(" (")[0] for x in stack.split(";")[1:]]
        if target in fr:
            i = fr.index(target)
            tot += n
            kids[fr[i + 1] if i + 1 < len(fr) else "<self>"] += n
print(f"{target}: {100 * tot / allmain:.1f}% of main samples")
for k, v in kids.most_common(15):
    print(f"  {100 * v / allmain:5.1f}%  {k}")
