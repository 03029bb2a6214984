"""Settings every test directory shares.

Hypothesis's per-example deadline (200 ms by default) is a timing assertion: on a busy
2-core CI machine one slow example fails a test whose behaviour is right. Every property
test here runs without it, so a failure always means a counterexample, never a slow box.
"""

from hypothesis import settings

settings.register_profile("swarmd", deadline=None)
settings.load_profile("swarmd")
