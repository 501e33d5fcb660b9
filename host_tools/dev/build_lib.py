"""``make lib``: the whole C controller as a static library and headers, for the host and for arm-none-eabi,
and ``boomctl-c`` (the Linux controller on SocketCAN) for the host.

    python -m host_tools.dev.build_lib [--out out/lib] [--json PATH]

Every file is compiled on its own with ``STRICT`` (-std=c99 -O2 -Wall -Wextra -Wpedantic -Wdouble-promotion
-Wfloat-conversion -Wconversion -Wshadow -Werror -ffp-contract=off), so a file that leans on another's
includes fails here. Layout::

    out/lib/include/          the library's headers (ob_app.h is the one a port includes, with ob_platform.h)
    out/lib/host/libopenboom.a, out/lib/host/boomctl-c
    out/lib/arm-none-eabi/libopenboom.a   (-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard;
                                           skipped, and said so, without the cross compiler)

It also checks the rule that the platform layer is the only code including OS or hardware headers: a
library file including anything but <stdint.h>, <stdbool.h> and <stddef.h> fails the build; and the
headers' rules (``header_rules``, ``header_alone``): each library ``ob_X.c`` has and includes its own
``ob_X.h``, the headers include each other without a circle, each compiles on its own.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys

from firmware.ccore import APP_HEADERS, APP_SOURCES, C_DIR, CORE_SOURCES, HEADERS

STRICT = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Wdouble-promotion", "-Wfloat-conversion",
          "-Wconversion", "-Wshadow", "-Werror", "-ffp-contract=off")
M4_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard")
PLATFORM_DIR = os.path.join(C_DIR, "platform")
LOOP_SOURCES = ("platform/ob_loop.c",)
LOOP_HEADERS = ("platform/ob_platform.h",)
LINUX_SOURCES = ("platform/linux/ob_platform_linux.c", "platform/linux/boomctl_c.c")
FREESTANDING = {"stdint.h", "stdbool.h", "stddef.h"}


def library_sources() -> tuple[str, ...]:
    return CORE_SOURCES + APP_SOURCES + LOOP_SOURCES


def library_headers() -> tuple[str, ...]:
    return HEADERS + APP_HEADERS + LOOP_HEADERS


def os_includes() -> list[str]:
    """Library files that include a system header other than the freestanding three ("file: <header>")."""
    bad = []
    for name in library_sources() + library_headers():
        with open(os.path.join(C_DIR, name), encoding="utf-8") as fh:
            for h in re.findall(r"^\s*#\s*include\s*<([^>]+)>", fh.read(), re.M):
                if h not in FREESTANDING:
                    bad.append(f"{name}: <{h}>")
    return bad


def _quoted_includes(name: str) -> list[str]:
    with open(os.path.join(C_DIR, name), encoding="utf-8") as fh:
        return [os.path.basename(h) for h in re.findall(r'^\s*#\s*include\s*"([^"]+)"', fh.read(), re.M)]


def header_rules() -> list[str]:
    """The headers mirror the modules (issue 24 item 13): every library file ``ob_X.c`` offers its functions
    and types through its own ``ob_X.h`` and includes it; the library headers include each other without a
    circle (a part never includes the core that includes it). Returns the breaches, empty when none."""
    bad = []
    heads = {os.path.basename(h): h for h in library_headers()}
    for src in library_sources():
        base = os.path.basename(src)
        if src.startswith("platform/"):
            continue
        own = base[:-2] + ".h"
        if own not in heads:
            bad.append(f"{base}: no header of its own ({own})")
        elif own not in _quoted_includes(src):
            bad.append(f"{base}: does not include its own header {own}")
    graph = {h: [i for i in _quoted_includes(p) if i in heads] for h, p in heads.items()}

    def walk(h: str, path: tuple[str, ...]) -> None:
        for i in graph[h]:
            if i in path:
                bad.append("include circle: " + " -> ".join(path[path.index(i):] + (i,)))
            elif len(path) < 32:
                walk(i, path + (i,))
    for h in sorted(graph):
        walk(h, (h,))
    return sorted(set(bad))


def header_alone(cc: str, flags: tuple[str, ...] = ()) -> list[str]:
    """Each library header compiled on its own (twice: its guard) with STRICT: the headers it names suffice."""
    import tempfile
    bad = []
    with tempfile.TemporaryDirectory(prefix="obhdr-") as tmp:
        for h in library_headers():
            tu = os.path.join(tmp, "one.c")
            with open(tu, "w") as fh:
                fh.write(f'#include "{os.path.basename(h)}"\n#include "{os.path.basename(h)}"\n')
            r = subprocess.run([cc, *flags, *STRICT, "-I", C_DIR, "-I", PLATFORM_DIR, "-fsyntax-only", tu],
                               capture_output=True, text=True)
            if r.returncode != 0:
                bad.append(f"{h}: does not compile on its own:\n{r.stderr.strip()}")
    return bad


def _run(cmd: list[str]) -> None:
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"build_lib: {' '.join(cmd)} failed:\n{r.stdout}{r.stderr}")


def build(out: str, cc: str, ar: str, flags: tuple[str, ...], tag: str) -> dict:
    """Compile every library file on its own into out/tag/obj, archive libopenboom.a; returns the figures."""
    obj_dir = os.path.join(out, tag, "obj")
    os.makedirs(obj_dir, exist_ok=True)
    incs = ("-I", C_DIR, "-I", PLATFORM_DIR)
    objs = []
    for src in library_sources():
        o = os.path.join(obj_dir, os.path.basename(src)[:-2] + ".o")
        _run([cc, *flags, *STRICT, *incs, "-c", os.path.join(C_DIR, src), "-o", o])
        objs.append(o)
    lib = os.path.join(out, tag, "libopenboom.a")
    if os.path.exists(lib):
        os.unlink(lib)
    _run([ar, "rcs", lib, *objs])
    return {"library": lib, "objects": len(objs)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/lib")
    ap.add_argument("--json", metavar="PATH")
    ap.add_argument("--host-only", action="store_true", help="only the host library and boomctl-c (a test's build)")
    a = ap.parse_args(argv)
    bad = os_includes()
    if bad:
        print("build_lib: library files include OS or hardware headers (only the platform layer may):\n  "
              + "\n  ".join(bad), file=sys.stderr)
        return 1
    bad = header_rules() + header_alone(os.environ.get("CC") or "cc")
    if bad:
        print("build_lib: the headers break their rules:\n  " + "\n  ".join(bad), file=sys.stderr)
        return 1
    inc = os.path.join(a.out, "include")
    os.makedirs(inc, exist_ok=True)
    for h in library_headers():
        shutil.copy2(os.path.join(C_DIR, h), os.path.join(inc, os.path.basename(h)))
    cc = os.environ.get("CC") or "cc"
    doc: dict = {"host": build(a.out, cc, "ar", (), "host")}
    exe = os.path.join(a.out, "host", "boomctl-c")
    _run([cc, *STRICT, "-I", C_DIR, "-I", PLATFORM_DIR, "-I", os.path.join(PLATFORM_DIR, "linux"), "-o", exe,
          *[os.path.join(C_DIR, s) for s in LINUX_SOURCES], doc["host"]["library"], "-lm"])
    doc["host"]["boomctl_c"] = exe
    if a.host_only:
        doc["arm-none-eabi"] = {"skipped": "--host-only"}
    elif shutil.which("arm-none-eabi-gcc"):
        doc["arm-none-eabi"] = build(a.out, "arm-none-eabi-gcc", "arm-none-eabi-ar", M4_FLAGS, "arm-none-eabi")
        r = subprocess.run(["arm-none-eabi-size", "-t", doc["arm-none-eabi"]["library"]], capture_output=True,
                           text=True)
        if r.returncode == 0:
            text, data, bss = (int(x) for x in r.stdout.splitlines()[-1].split()[:3])
            doc["arm-none-eabi"].update({"text": text, "data": data, "bss": bss})
    else:
        doc["arm-none-eabi"] = {"skipped": "arm-none-eabi-gcc not installed (apt-get install gcc-arm-none-eabi "
                                           "libnewlib-arm-none-eabi)"}
    for tag, d in doc.items():
        print(f"{tag}: {json.dumps(d)}")
    if a.json:
        from firmware.files import atomic_write_json
        atomic_write_json(a.json, doc, indent=2, sort_keys=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
