"""Controller core: the 1 ms tick, estimation, reference, observers, control laws, supervisor.

Pure: no I/O, no clock, no logging inside the tick; time and samples are handed in through
``firmware.records``. Imports nothing from ``hal``, ``sim_target`` or ``host_tools`` and no hardware
package, and has no side effects at import.
"""
