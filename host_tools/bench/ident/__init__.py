"""Identification internals; the public face and the model's description is ``host_tools.bench.identify``."""
