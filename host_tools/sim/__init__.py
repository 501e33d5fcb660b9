"""``boom-sim`` experiments on the SIL plant: compare (the paper's table), faults (the fault matrix), robust
(parameter-error sweep, ``make robust``), soak (two-process endurance run, ``make soak``); ``cli`` is the
``boom-sim`` entry point.
"""
