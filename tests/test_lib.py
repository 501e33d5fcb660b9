"""make lib's rules, checked cheaply here (the build itself is `make lib`, which CI runs)."""

from __future__ import annotations

import glob
import os

from host_tools.dev import build_lib


def test_only_the_platform_layer_includes_os_headers():
    assert build_lib.os_includes() == []


def test_every_target_file_is_in_the_library_build():
    """A new firmware/c/ob_*.c (not a host binding) cannot escape the strict per-file build of make lib."""
    c_dir = build_lib.C_DIR
    have = {os.path.basename(p) for p in glob.glob(os.path.join(c_dir, "ob_*.c")) if "binding" not in p}
    assert have <= {os.path.basename(s) for s in build_lib.library_sources()}
    heads = {os.path.basename(p) for p in glob.glob(os.path.join(c_dir, "ob_*.h"))}
    assert heads <= {os.path.basename(h) for h in build_lib.library_headers()}


def test_each_file_its_own_header_and_no_include_circle(tmp_path):
    """Each library .c offers its functions through its own header, which it includes; no header circle."""
    assert build_lib.header_rules() == []
    # and the rule can fail: a part's header that includes the core (which includes it) is a circle
    import shutil
    d = tmp_path / "c"
    shutil.copytree(build_lib.C_DIR, d, ignore=shutil.ignore_patterns("build", "__pycache__", "*.so", "*.o"))
    h = d / "ob_adapt.h"
    h.write_text(h.read_text().replace('#include "ob_params.h"', '#include "ob_params.h"\n#include "ob_core.h"'))
    old = build_lib.C_DIR
    try:
        build_lib.C_DIR = str(d)
        bad = build_lib.header_rules()
    finally:
        build_lib.C_DIR = old
    assert any("include circle" in b and "ob_core.h" in b and "ob_adapt.h" in b for b in bad)
