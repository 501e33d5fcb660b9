"""Development-only scripts, not part of a user's workflow: ``perf`` (``make bench`` -> bench.json) with its
core and HAL timers, and ``core_devloop`` (the core against the bare plant, no drivers).
"""
