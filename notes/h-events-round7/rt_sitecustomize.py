# ruff: noqa  (a measurement script kept with its note, not part of the package)
"""rt1: with EV7_RT=<prio>, the daemons of any tree put their loop thread on SCHED_RR for good (as cb10bd7)."""

import os

if os.environ.get("EV7_RT"):
    import importlib, logging

    def _install():
        d = importlib.import_module("swarmd.daemon")
        loop = d.Daemon._loop

        def _loop(self):
            try:
                os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(int(os.environ["EV7_RT"])))
            except OSError as err:
                logging.getLogger("swarmd").warning("rt: %s", err)
            return loop(self)

        d.Daemon._loop = _loop

    _install()
