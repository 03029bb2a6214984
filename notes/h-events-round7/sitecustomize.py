# ruff: noqa  (a measurement script kept with its note, not part of the package)
"""Event-path tracer for H-events (not part of the project). Active only with EVTRACE_DIR.

Monkeypatches the daemon and the bus bench to record wall-clock ns per stage of one event."""

import os

_DIR = os.environ.get("EVTRACE_DIR")
if _DIR:
    import atexit
    import json
    import threading
    import time

    _rec = []
    _lock = threading.Lock()
    _who = {"agent": None, "role": "proc"}

    def rec(stage, **kw):
        kw["t"] = time.time_ns()
        kw["c"] = time.thread_time_ns()
        kw["s"] = stage
        _rec.append(kw)

    def _dump():
        path = os.path.join(_DIR, f"{_who['role']}-{_who['agent'] or ''}-{os.getpid()}.jsonl")
        out = []
        for r in _rec:
            p = r.pop("payload", None)
            if p is not None:
                try:
                    from protocol import codec
                    from protocol.models import AgentState

                    st = codec.decode(p, AgentState)
                    r["phi"] = st.phi_revision
                    r["ek"] = st.events_known
                except Exception:
                    pass
            out.append(json.dumps(r))
        with open(path, "w") as f:
            f.write("\n".join(out) + "\n")

    atexit.register(_dump)

    def _eid(key):
        parts = key.split("/")
        if "event" in parts:
            return parts[parts.index("event") + 1]
        return None

    def _patch_daemon(mod):
        from swarmd import bus, store
        from swarmd import core as core_mod

        D = mod.Daemon
        init = D.__init__

        def __init__(self, config):
            _who["agent"] = config.agent
            _who["role"] = "daemon"
            init(self, config)

        D.__init__ = __init__
        run = D.run

        def run_(self):
            try:
                return run(self)
            finally:
                _dump()

        D.run = run_

        W = bus.WakingInbox
        wcall = W.__call__

        def wakecall(self, sample):
            key = str(sample.key_expr)
            e = _eid(key)
            if e is not None:
                rec("arrive", e=e)
            elif key.endswith("/relay"):
                rec("arrive_relay")
            wcall(self, sample)

        W.__call__ = wakecall

        take = D.take

        def take_(self, inbound, now, via="put"):
            e = _eid(inbound.key)
            if e is None:
                return take(self, inbound, now, via)
            rec("take0", e=e, via=via, urgent=_who.get("urgent", False))
            r = take(self, inbound, now, via)
            rec("take1", e=e)
            return r

        D.take = take_

        tu = D.take_urgent

        def take_urgent(self, bus_, deadline):
            rec("urgent0", q=len(bus_.event_inbox.queue))
            _who["urgent"] = True
            try:
                return tu(self, bus_, deadline)
            finally:
                _who["urgent"] = False
                rec("urgent1")

        D.take_urgent = take_urgent

        tk = D.tick

        def tick(self, now):
            rec("tick0")
            try:
                return tk(self, now)
            finally:
                rec("tick1")

        D.tick = tick
        dr = D.drain

        def drain(self, bus_, now):
            rec("drain0")
            try:
                return dr(self, bus_, now)
            finally:
                rec("drain1")

        D.drain = drain
        fd_ = D.feed

        def feed(self, item, query=None):
            name = type(item).__name__
            if name == "LinkChange":
                rec("link", key=item.key, alive=item.alive)
            if name == "Tick":
                with open("/proc/thread-self/schedstat") as f:
                    rec("ctl0", q=f.read().split())
                try:
                    return fd_(self, item, query)
                finally:
                    with open("/proc/thread-self/schedstat") as f:
                        rec("ctl1", q=f.read().split())
            return fd_(self, item, query)

        D.feed = feed
        co = D.carry_out

        def carry_out(self, effect, now, query):
            if type(effect).__name__ == "Fetch":
                rec(
                    "fetch",
                    reason=effect.reason,
                    deferred=bool(self.bus is not None and self.bus.replies.replies),
                )
            return co(self, effect, now, query)

        D.carry_out = carry_out

        S = store.Store
        fl = S.flush

        def flush(self, now=None, written=None):
            keys = [k for (kind, k) in self._pending if kind == "event"]
            if keys:
                inner = written

                def written_(inner=inner, keys=keys):
                    rec("written", es=keys)
                    if inner is not None:
                        return inner()

                written = written_
            extra = {} if written is None else {"written": written}
            if not keys:
                return fl(self, now, **extra)
            rec("flush0", es=keys)
            r = fl(self, now, **extra)
            rec("flush1", es=keys, ok=r)
            return r

        S.flush = flush
        ap = S._append

        def _append(self, path, data, *a):
            rec("append0")
            return ap(self, path, data, *a)

        S._append = _append

        C = core_mod.AgentCore
        rc = C._recompose

        def _recompose(self):
            dirty = self._phi_dirty
            if not dirty:
                return rc(self)
            rec("recompose0")
            r = rc(self)
            rec("recompose1", phi=self.phi_revision, ek=len(self._events))
            return r

        C._recompose = _recompose

        O = bus.Outbox
        oput = O.put

        class _Proxy:
            def __init__(self, real, key, payload):
                self.real, self.key, self.payload = real, key, payload

            def put(self, payload):
                rec("state_sent", key=self.key, payload=payload)
                return self.real.put(payload)

        def put(self, key, payload, publisher=None):
            if key.endswith("/state") and publisher is not None:
                rec("state_queued", key=key, payload=payload)
                publisher = _Proxy(publisher, key, payload)
            return oput(self, key, payload, publisher)

        O.put = put

    def _patch_bench(mod):
        te = mod.track_event

        def track_event(observer, roots, event_id, base, t_pub, sink):
            _who["role"] = "bench"
            w, v, p = te(observer, roots, event_id, base, t_pub, sink)
            _rec.append(
                {
                    "s": "bench",
                    "e": event_id,
                    "t_pub": t_pub,
                    "written": w,
                    "phi": p,
                    "base_phi": {a: s.phi_revision for a, s in base.items()},
                    "t": time.time_ns(),
                }
            )
            return w, v, p

        mod.track_event = track_event
        from tools.ops import observe

        put = observe.SwarmObserver.put

        def oput(self, key, payload):
            rec("put0", e=_eid(key))
            put(self, key, payload)
            rec("put1", e=_eid(key))

        observe.SwarmObserver.put = oput

    def _install():
        import importlib

        _patch_daemon(importlib.import_module("swarmd.daemon"))
        _patch_bench(importlib.import_module("tools.bench.bus_phases"))
        _who["role"] = "proc"

    _install()
