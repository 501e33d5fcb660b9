"""Hardware abstraction: the CAN database (one DBC), its hot-path codecs and E2E, the CAN device drivers
(valve, I/O node, ultrasonic tips) and the SBG Ellipse serial driver.

May import ``firmware.records`` (drivers decode straight into the core's sample records); never imports
``sim_target`` or ``host_tools``. Buses are opened only from a python-can config string (``hal.bus``).
"""
