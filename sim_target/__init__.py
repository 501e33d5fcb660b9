"""Software-in-the-loop target: plant model, excitation and terrain, sensor models, device emulators (one
per ``hal`` driver, same module names), the lockstep runner and the plant process (``boom-sim serve``).

Imports ``hal`` protocol definitions (never re-declares a frame layout) and ``firmware`` records/params.
"""
