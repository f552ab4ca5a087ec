"""The ``pushvs`` command's persistent compilation cache (pushvs_jax/compile_cache.py): which directory it
picks, that it is off where it should be, that a command passes its ``--compile-cache`` on, and that a
compile really lands in the directory."""

import os
import subprocess
import sys

import jax
import pytest

from pushvs_jax import cli
from pushvs_jax.compile_cache import ENV_VAR, configure_compile_cache, default_cache_dir


@pytest.fixture
def jax_cache_config(monkeypatch):
    """JAX's cache settings as they were before the test, restored after it (they are process-wide)."""
    saved = (jax.config.jax_compilation_cache_dir, jax.config.jax_persistent_cache_min_compile_time_secs)
    monkeypatch.delenv(ENV_VAR, raising=False)
    jax.config.update("jax_compilation_cache_dir", None)
    yield
    jax.config.update("jax_compilation_cache_dir", saved[0])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", saved[1])


def test_default_directory_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert default_cache_dir() == tmp_path / "pushvs_jax" / "xla"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert str(default_cache_dir()) == os.path.join(os.path.expanduser("~"), ".cache", "pushvs_jax", "xla")


def test_gpu_default_is_on_cpu_default_is_off(jax_cache_config, monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert configure_compile_cache(None, backend="cpu") is None
    assert jax.config.jax_compilation_cache_dir is None
    path = configure_compile_cache(None, backend="gpu")
    assert path == tmp_path / "pushvs_jax" / "xla" and path.is_dir()
    assert jax.config.jax_compilation_cache_dir == str(path)


def test_flag_then_environment_then_jax_own(jax_cache_config, monkeypatch, tmp_path):
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "env"))
    assert configure_compile_cache(str(tmp_path / "flag"), backend="cpu") == tmp_path / "flag"
    assert configure_compile_cache(None, backend="cpu") == tmp_path / "env"
    assert jax.config.jax_compilation_cache_dir == str(tmp_path / "env")
    monkeypatch.setenv(ENV_VAR, "OFF")
    assert configure_compile_cache(None, backend="gpu") is None
    assert configure_compile_cache("off", backend="gpu") is None
    monkeypatch.delenv(ENV_VAR)
    jax.config.update("jax_compilation_cache_dir", str(tmp_path / "users"))  # the user's JAX_COMPILATION_CACHE_DIR
    assert configure_compile_cache(None, backend="gpu") == tmp_path / "users"


def test_unwritable_directory_warns_and_goes_on(jax_cache_config, tmp_path, caplog):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with caplog.at_level("WARNING", logger="pushvs_jax"):
        assert configure_compile_cache(str(blocker / "xla"), backend="gpu") is None
    assert jax.config.jax_compilation_cache_dir is None
    assert "cannot be created" in caplog.text and str(blocker / "xla") in caplog.text


@pytest.mark.parametrize("command", ["demo", "reproduce-paper", "run", "bench", "optimize", "sensitivity"])
def test_every_compiling_command_takes_the_flag(command, monkeypatch, tmp_path):
    seen = []
    monkeypatch.setattr(cli, "configure_compile_cache", seen.append)
    for name in ["_demo", "_reproduce", "_run", "_bench", "_optimize", "_sensitivity"]:
        monkeypatch.setattr(cli, name, lambda args: 0)
    argv = [command, "--compile-cache", str(tmp_path)]
    if command in ("run", "optimize", "sensitivity"):
        argv.append("experiments/paper.toml")  # their config argument (not read: the command is replaced)
    if command != "demo":
        argv += ["--out", str(tmp_path / "out")]
    assert cli.main(argv) == 0
    assert seen == [str(tmp_path)]


def test_plot_starts_no_cache(monkeypatch, tmp_path):
    seen = []
    monkeypatch.setattr(cli, "configure_compile_cache", seen.append)
    monkeypatch.setattr(cli, "_plot", lambda args: 0)
    assert cli.main(["plot", str(tmp_path)]) == 0
    assert seen == []


def test_a_compile_lands_in_the_directory(tmp_path):
    """In a fresh process (JAX decides once per process whether it caches): the executable is written."""
    code = (
        "import sys, jax\n"
        "from pushvs_jax.compile_cache import configure_compile_cache\n"
        "configure_compile_cache(sys.argv[1], backend='cpu')\n"
        "jax.config.update('jax_persistent_cache_min_compile_time_secs', 0.0)\n"
        "print(jax.jit(lambda x: 2 * x + 1)(20.0))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != ENV_VAR}
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "41.0"
    assert any(p.name.endswith("-cache") for p in tmp_path.iterdir()), sorted(os.listdir(tmp_path))
