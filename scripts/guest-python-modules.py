"""Prints the standard-library files (modules, packages, extension
modules) that pydronecan's servo node imports, for scripts/vcan-guest.sh
to copy into the guest. Run with the interpreter to copy (not a virtual
environment's, and without -S: what its own start imports is listed too):
    python guest-python-modules.py SITE_PACKAGES_WITH_DRONECAN
"""

import os
import sys
import sysconfig

sys.path.insert(0, sys.argv[1])

# what tests/interop/dronecan_servo.py and the interpreter's start need
import dronecan  # noqa: E402,F401
import dronecan.driver.socketcan  # noqa: E402,F401
import dronecan.node  # noqa: E402,F401
import math  # noqa: E402,F401
import os  # noqa: E402,F401
import site  # noqa: E402,F401
import socket  # noqa: E402,F401
import struct  # noqa: E402,F401
import time  # noqa: E402,F401

stdlib = sysconfig.get_paths()["stdlib"]
files = set()
for m in list(sys.modules.values()):
    f = getattr(m, "__file__", None)
    if not f or not f.startswith(stdlib):
        continue
    # a package whole, a module with its cached byte code
    files.add(os.path.dirname(f) if os.path.basename(f) == "__init__.py" else f)
for f in sorted(files):
    print(f)
