"""`python -m priorstore ...`: the `priorstore` command, for callers that start it with this
interpreter (the client's embedded store)."""

from .ops.cli import main

main()
