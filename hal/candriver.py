"""Shared receive path of the CAN drivers (NVI: policy here, per-message decoding in the drivers).

Every received frame of a driver's IDs goes through ``RxChannel.handle``: DLC check, E2E check (messages
with an ``E2EDataID`` in the DBC), struct decode, then the driver's ``on_values`` which range-checks and
writes ``firmware.records.Sample`` objects. Each frame lands in exactly one of the counters ``ok``,
``wrong_dlc``, ``e2e_errors``, ``repeated``, ``invalid`` (decoded, but a value refused); ``on_values``
returns True (used), False (refused) or None (no new data), so
``frames == ok + wrong_dlc + e2e_errors + repeated + invalid`` always holds.
"""

from __future__ import annotations

from firmware.records import Inputs, LinkHealth, Sample, SampleStatus
from hal.e2e import E2EChecker, E2EStatus
from hal.protocol import Codec

_E2E_OK = E2EStatus.OK
_E2E_SOMELOST = E2EStatus.OKSOMELOST
_E2E_REPEATED = E2EStatus.REPEATED


class DriverStats:
    """Per-driver counters (only grow)."""

    __slots__ = (
        "frames",
        "ok",
        "wrong_dlc",
        "e2e_errors",
        "repeated",
        "invalid",
        "lost",
        "range_errors",
        "device_errors",
        "implausible",
        "timeouts",
        "unknown_ids",
        "send_failures",
        "bus_errors",
        "bus_off",
    )
    frames: int
    ok: int
    wrong_dlc: int
    e2e_errors: int
    repeated: int
    invalid: int
    lost: int
    range_errors: int
    device_errors: int
    implausible: int  # in range but physically implausible (a tip reading's spike): not used
    timeouts: int
    unknown_ids: int
    send_failures: int
    bus_errors: int
    bus_off: int

    def __init__(self) -> None:
        for name in self.__slots__:
            setattr(self, name, 0)

    def as_dict(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in self.__slots__}


class RxChannel:
    """One received message of one driver."""

    __slots__ = ("codec", "checker", "on_values", "samples", "stats", "link", "length", "decode",
                 "last_us", "timeout_us", "timed_out")

    def __init__(self, codec: Codec, on_values, samples: tuple[Sample, ...], stats: DriverStats,
                 link: LinkHealth, timeout_us: int | None = None) -> None:
        self.codec = codec
        self.checker = E2EChecker(codec.data_id) if codec.data_id else None
        self.on_values = on_values
        self.samples = samples
        self.stats = stats
        self.link = link
        self.length = codec.length
        self.decode = codec.decode
        self.last_us = -1
        # 3 periods, at least 6 ms (can_and_safety.md 4.5 stale-timeout table)
        self.timeout_us = timeout_us if timeout_us is not None else max(3 * codec.cycle_us, 6000)
        self.timed_out = False

    def _reject(self, status: SampleStatus) -> None:
        for s in self.samples:
            s.reject(status)

    def handle(self, data, now_us: int) -> None:
        st = self.stats
        st.frames += 1
        if len(data) != self.length:
            st.wrong_dlc += 1
            self.link.wrong_dlc += 1
            self._reject(SampleStatus.E2E_ERROR)
            return
        chk = self.checker
        if chk is not None:
            status = chk.check(data)
            if status is _E2E_REPEATED:
                st.repeated += 1  # frozen sender: no new data; staleness shows it to the supervisor
                return
            if status is _E2E_SOMELOST:
                st.lost += 1
            elif status is not _E2E_OK:
                st.e2e_errors += 1
                self.link.e2e_errors += 1
                self._reject(SampleStatus.E2E_ERROR)
                return
        self.last_us = now_us
        self.timed_out = False
        r = self.on_values(self.decode(data), now_us)
        if r:
            st.ok += 1
        elif r is None:
            st.repeated += 1  # the device says: no new measurement
        else:
            st.invalid += 1

    def check_timeout(self, now_us: int) -> None:
        if self.last_us >= 0 and not self.timed_out and now_us - self.last_us > self.timeout_us:
            self.timed_out = True
            self.stats.timeouts += 1


class CanDriver:
    """Base of the CAN drivers: owns the stats and the RX channels; the Hal dispatches frames by ID."""

    def __init__(self, inputs: Inputs) -> None:
        self.inputs = inputs
        self.link = inputs.link
        self.stats = DriverStats()
        self.rx: dict[int, RxChannel] = {}

    def _add_rx(self, codec: Codec, on_values, samples: tuple[Sample, ...]) -> RxChannel:
        ch = RxChannel(codec, on_values, samples, self.stats, self.link)
        self.rx[codec.frame_id] = ch
        return ch

    def handlers(self) -> dict[int, object]:
        """frame id -> ``handle(data, now_us)`` for the Hal's dispatch table."""
        return {fid: ch.handle for fid, ch in self.rx.items()}

    def check_timeouts(self, now_us: int) -> None:
        for ch in self.rx.values():
            ch.check_timeout(now_us)


def accept(sample: Sample, value, lo: float, hi: float, now_us: int) -> bool:
    """Range-check ``value`` and update or reject ``sample``. NaN fails both comparisons."""
    if lo <= value <= hi:
        sample.update(float(value), now_us)
        return True
    sample.reject(SampleStatus.OUT_OF_RANGE)
    return False
