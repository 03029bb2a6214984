# ruff: noqa: E402, E501, SIM115  (a throw-away diagnostic of round 6)
"""Seed 1 replica: each agent's view of the swarm's c_k against the truth, and the pair's directions."""

import json
import sys

import numpy as np

from swarmd.vehicle.mavlink_config import MavlinkConfig
from tools.bench import ground_mavlink as gm
from tools.sim.inprocess import InProcessSwarm

seed = int(sys.argv[1]) if len(sys.argv) > 1 else 1
opts = json.loads(sys.argv[2]) if len(sys.argv) > 2 else None
sc = gm.replica_scenario(gm.rover_scenario(seed, 3, 120.0))
rovers = []
fac = gm._replica_factory(sc, MavlinkConfig().telemetry_hz, rovers)
ov = {"controller_options": opts} if opts else None
swarm = InProcessSwarm(sc, overrides=ov, vehicle_factory=fac)
log = []
for aid, core in swarm.cores.items():
    ctl = core.controller
    orig = ctl.step

    def wrapped(
        state, own_ck, own_w, swarm_ck, swarm_w, agents, phik, peers_ahead=None, _o=orig, _a=aid
    ):
        out = _o(state, own_ck, own_w, swarm_ck, swarm_w, agents, phik, peers_ahead)
        log.append(
            (
                _a,
                state.copy(),
                own_ck.copy(),
                own_w,
                swarm_ck.copy(),
                swarm_w,
                agents,
                out.control.copy(),
                out.plan.copy(),
            )
        )
        return out

    ctl.step = wrapped
rec = swarm.run()
basis = next(iter(swarm.cores.values())).basis
np.save("/tmp/hmav/log_meta.npy", np.array([len(log)]))
truth = [np.array([(x, y) for _, x, y in r.truth]) for r in rovers]
import pickle

pickle.dump(
    {
        "log": log,
        "truth": truth,
        "lengths": basis.lengths,
        "k": basis.k,
        "dt": sc.dt,
        "ids": sorted(swarm.cores),
    },
    open(f"/tmp/hmav/diag{seed}.pkl", "wb"),
)
print(len(log), [t.shape for t in truth])
