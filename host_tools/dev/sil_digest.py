"""Digests of a few recorded lockstep runs, to prove a speed change left the SIL's results alone, bit for bit.

    python -m host_tools.dev.sil_digest [--json FILE]        # on the tree before, then after; compare the two

Each run (lab and field, three laws, both cores) is recorded (``RunConfig.log_dir``) and kept with its
series; its digest covers the seam log's records (every input the core read, every command and estimate
it produced) and header (less ``meta``: the recorder's free text), the IMU byte stream (imu.sbg) and the
whole run summary (metrics, mode counts, monitor peaks, every 10 ms series). Two trees that print the same
digests ran the same SIL: same frames and bytes into the drivers, same core outputs, same plant.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile

# (scenario, controller, seed, simulated s, core): a terrain and a bench case, an observer law, a baseline
# and an integral law, and the C controller behind the same plant and emulators
RUNS = (("lab", "nrcdc", 1, 3.0, "py"), ("field", "flc", 2, 2.5, "py"), ("lab", "rfci", 3, 2.0, "py"),
        ("field", "nrcdc", 4, 2.0, "c"))


def _h(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:16]


def digest(scenario: str, controller: str, seed: int, duration_s: float, core: str) -> dict:
    from firmware import seamlog
    from sim_target import lockstep as L
    with tempfile.TemporaryDirectory(prefix="sil-digest-") as tmp:
        r = L.run(L.RunConfig(scenario, controller, seed=seed, duration_s=duration_s, core=core, log_dir=tmp,
                              keep_series=True))
        summary = r.summary()
        log = seamlog.read(os.path.join(tmp, "seam.bin"))
        header = {k: v for k, v in log.header.items() if k != "meta"}
        with open(os.path.join(tmp, "imu.sbg"), "rb") as fh:
            imu = fh.read()
    return {"seam": _h((repr(log.items) + json.dumps(header, sort_keys=True)).encode()),
            "seam_records": len(log.items), "imu_sbg": _h(imu), "imu_bytes": len(imu),
            "summary": _h(json.dumps(summary, sort_keys=True, default=str).encode()),
            "Me_deg": summary["metrics"]["Me_deg"], "modes": summary["metrics"]["modes"]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m host_tools.dev.sil_digest", description=__doc__.split("\n")[0])
    p.add_argument("--json", metavar="FILE", default="-", help="where to write the digests (default: stdout)")
    args = p.parse_args(argv)
    doc = {f"{sc}-{law}-s{seed}-{d:g}s-{core}": digest(sc, law, seed, d, core) for sc, law, seed, d, core in RUNS}
    text = json.dumps(doc, indent=1, sort_keys=True) + "\n"
    if args.json == "-":
        sys.stdout.write(text)
    else:
        from firmware.files import atomic_write_bytes
        atomic_write_bytes(args.json, text.encode())
    return 0


if __name__ == "__main__":
    sys.exit(main())
