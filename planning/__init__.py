"""Pure computation for celld: geometry, mechanics and the planners of Akella (1996).

``planning`` imports nothing of ours outside itself and does no I/O: parts and
stations reach it as validated values, plans leave it as immutable data.
"""
