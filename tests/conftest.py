"""Test-wide settings.

float64 is enabled for every test process, so that test order under
pytest-xdist never changes a result; float32 tests pass float32 inputs
explicitly and check that the output stays float32.
"""

import os
import sys

os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
# The commands' persistent compile cache stays off in the suite (a test that wants one names its directory):
# tests neither write the user's cache nor depend on what an earlier run left there.
os.environ["PUSHVS_COMPILE_CACHE"] = "off"

# XLA:CPU's older fusion emitters: a third less compile, the same run time (pushvs_jax/xla_flags.py); the
# commands the tests start apply them too, in pushvs_jax.cli.main.
from pushvs_jax.xla_flags import apply_cpu_compile_flags  # noqa: E402

apply_cpu_compile_flags()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
sys.path.insert(0, os.path.dirname(__file__))

from hypothesis import settings  # noqa: E402

settings.register_profile("ci", deadline=None, max_examples=40, derandomize=True)
settings.load_profile("ci")
