"""Host tools: bench calibration and identification (``boom-bench``), experiments, metrics, reports and
log tools. May import every other package.
"""
