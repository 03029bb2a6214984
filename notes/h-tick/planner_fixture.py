import gzip, json, pickle, sys
import numpy as np
def arr(a):
    return None if a is None else np.asarray(a, dtype=np.float64).tolist()
def enc(agent, state, velocity, desired, plan, world, limits, min_speed, stalled):
    return {
        "agent": agent, "state": arr(state), "velocity": list(map(float, velocity)),
        "desired": arr(desired), "plan": arr(plan),
        "lengths": list(map(float, world.lengths)), "zones": [arr(z) for z in world.zones],
        "peers": [{"agent": p.agent, "position": list(map(float, p.position)), "velocity": list(map(float, p.velocity)),
                   "age": float(p.age), "path": arr(p.path), "path_dt": float(p.path_dt), "path_age": float(p.path_age)} for p in world.peers],
        "limits": {k: getattr(limits, k) for k in ("speed","turn_rate","decel","radius","separation","margin","yield_margin","skid_steer","horizon","dt")},
        "min_speed": float(min_speed), "stalled": float(stalled),
    }
out = []
bus = pickle.load(open("/tmp/tick-cap-bus.pkl", "rb"))
out += [enc(*args) for args, _ in bus[::10]]
zoned = pickle.load(open("/tmp/stall/d8zones.pkl", "rb"))
n = 0
for key, entries in zoned.items():
    for entry in entries[::12]:
        out.append(enc(key[0], *entry[1])); n += 1
with gzip.open("tests/agents/planner_bus_calls.json.gz", "wt") as f:
    json.dump(out, f, separators=(",", ":"))
print(len(out), "calls", n, "with zones")
