"""The Linux watchdog device (``/dev/watchdog``) behind ``App(watchdog=...)``.

The kernel's watchdog API: every write is a keep-alive; closing after writing the magic character "V"
disarms the watchdog (drivers with "nowayout" ignore it, which is what a machine should configure: then
only a running, healthy loop keeps the valve powered). The hardware (a window watchdog with its own time
base whose output drops the valve's stage supply or a pilot-oil shut-off, docs/safety.md section 3) is
outside this process; this module only services it. Not used in the SIL, which models the hardware in
``sim_target.lockstep.SilWatchdog``.
"""

from __future__ import annotations

import os


class LinuxWatchdog:
    """``kick()`` writes one byte to the device; ``close(disarm=True)`` writes the magic "V" first."""

    def __init__(self, path: str = "/dev/watchdog") -> None:
        self.path = path
        self.fd = os.open(path, os.O_WRONLY | os.O_CLOEXEC)
        self.kicks = 0
        self.errors = 0

    def kick(self) -> None:
        try:
            os.write(self.fd, b"\0")
            self.kicks += 1
        except OSError:
            self.errors += 1  # the device refused the service: the hardware will act

    def close(self, disarm: bool = True) -> None:
        if self.fd < 0:
            return
        try:
            if disarm:
                os.write(self.fd, b"V")
        except OSError:
            pass
        finally:
            os.close(self.fd)
            self.fd = -1
