"""`python -m tools.mavsim run ...`."""

from tools.mavsim.cli import app

app()
