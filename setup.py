"""The install compiles the C core (issue 14): ``pip install [-e] .`` and ``make setup`` build firmware/c with the
system C compiler into firmware/c/build/, where firmware.ccore loads it (everything else is in pyproject.toml).

No compiler: the install stops with an error naming it; ``OPENBOOM_NO_CCORE=1`` installs without the C core
(``--core c`` then compiles on first use, with the same error if there is still no compiler).
"""

import os
import shutil
import sys

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = os.path.dirname(os.path.abspath(__file__))


def build_ccore(build_lib: str | None) -> str | None:
    """Compile into the source tree's firmware/c/build (gitignored) and, for a wheel (``build_lib``), copy the
    library into the package; SystemExit with the compiler's name when there is none."""
    if os.environ.get("OPENBOOM_NO_CCORE"):
        print("openboom: OPENBOOM_NO_CCORE set: the C core is not compiled at install", file=sys.stderr)
        return None
    sys.path.insert(0, HERE)
    from firmware import ccore

    try:
        path = ccore.build(ccore.INSTALL_DIR)
    except ccore.CCoreError as e:
        raise SystemExit(f"openboom install: {e}\n(OPENBOOM_NO_CCORE=1 installs without the C core)") from None
    print(f"openboom: C core built: {path}", file=sys.stderr)
    if build_lib is not None:
        dest = os.path.join(build_lib, "firmware", "c", "build")
        os.makedirs(dest, exist_ok=True)
        path = shutil.copy2(path, os.path.join(dest, os.path.basename(path)))
    return path


class BuildPyWithCCore(build_py):
    def run(self) -> None:
        super().run()
        build_ccore(None if getattr(self, "editable_mode", False) else self.build_lib)


if __name__ == "__main__":  # setuptools' build backend runs this file as __main__
    setup(cmdclass={"build_py": BuildPyWithCCore})
