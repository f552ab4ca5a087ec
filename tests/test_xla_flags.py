"""pushvs_jax.xla_flags: the CPU compile flags are added to XLA_FLAGS, a flag the user named is left alone."""

import os
import subprocess
import sys

from pushvs_jax.xla_flags import CPU_FLAGS, apply_cpu_compile_flags


def test_the_flags_are_added_to_an_empty_or_unrelated_setting():
    env: dict[str, str] = {}
    assert apply_cpu_compile_flags(env) == ["--xla_cpu_use_fusion_emitters=false"]
    assert env["XLA_FLAGS"] == "--xla_cpu_use_fusion_emitters=false"
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=4"}
    apply_cpu_compile_flags(env)
    assert env["XLA_FLAGS"].split() == ["--xla_force_host_platform_device_count=4", "--xla_cpu_use_fusion_emitters=false"]
    assert apply_cpu_compile_flags(env) == [] and env["XLA_FLAGS"].count("fusion_emitters") == 1  # idempotent


def test_a_flag_the_user_set_is_kept_as_set():
    for value in ("--xla_cpu_use_fusion_emitters=true", "-xla_cpu_use_fusion_emitters=true"):
        env = {"XLA_FLAGS": f"--xla_dump_to=/tmp/x {value}"}
        assert apply_cpu_compile_flags(env) == []
        assert env["XLA_FLAGS"] == f"--xla_dump_to=/tmp/x {value}"


def test_a_jaxlib_whose_xla_may_not_know_the_flag_gets_none():
    """XLA ends the process on an unknown flag: outside the releases checked, nothing is added."""
    for version in ("0.11.2", "0.8.3", "1.0.0", "garbage"):
        env = {"XLA_FLAGS": "--xla_dump_to=/tmp/x"}
        assert apply_cpu_compile_flags(env, jaxlib_version=version) == [] and env == {"XLA_FLAGS": "--xla_dump_to=/tmp/x"}
    env = {}
    assert apply_cpu_compile_flags(env, jaxlib_version="0.9.2") == ["--xla_cpu_use_fusion_emitters=false"]


def test_the_suite_and_the_command_compile_with_them():
    """conftest applies them before JAX starts; `pushvs` does first thing in main(), before any computation."""
    assert all(f"--{k}={v}" in os.environ["XLA_FLAGS"].split() for k, v in CPU_FLAGS.items())
    code = (
        "import os, contextlib, io\n"
        "from pushvs_jax.cli import main\n"
        "with contextlib.suppress(SystemExit), contextlib.redirect_stdout(io.StringIO()):\n"
        "    main(['--version'])\n"
        "print(os.environ['XLA_FLAGS'])\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["--xla_cpu_use_fusion_emitters=false"]
