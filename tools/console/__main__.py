"""`python -m tools.console`: run the operator console on its own."""

from tools.console import main

main()
