"""``boom-bench`` calibration on the rig (or its SIL twin): decode/busload (``cli``, the entry point), zero,
excite (plan and session), identify (fit, ``sil_ident`` for simulated recordings), replay, monitor, report.
"""
