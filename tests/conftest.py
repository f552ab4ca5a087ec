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

# The suite's programs compile at XLA's lowest backend (LLVM) optimisation level: the suite is mostly XLA
# compiling, its batches are tiny, and a program compiles in 30-40 % less time and runs slower (tests/README.md).
# Results agree with the default level's to rounding, not bit for bit (1e-8 relative after a 120 s closed loop),
# so the golden commands run at XLA's defaults, as users' do (tests/test_golden.py gives them no XLA_FLAGS) and
# still hold the code to 1e-9.  Set before JAX starts, so that the commands the tests start inherit it; a level
# that XLA_FLAGS names already is kept.
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()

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
