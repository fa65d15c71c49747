"""The package's XLA compile level: added to XLA_FLAGS, never over the user's."""

import os
import subprocess
import sys

from mirror_neurons.data.support.xla import COMPILE_LEVEL, LEVEL_FLAG, use_compile_level


def test_the_level_is_added_to_flags_that_set_none():
    env = {}
    use_compile_level(env)
    assert env == {"XLA_FLAGS": f"{LEVEL_FLAG}={COMPILE_LEVEL}"}
    env = {"XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false"}
    use_compile_level(env)
    assert env["XLA_FLAGS"] == f"--xla_cpu_multi_thread_eigen=false {LEVEL_FLAG}={COMPILE_LEVEL}"
    use_compile_level(env)  # once only
    assert env["XLA_FLAGS"].count(LEVEL_FLAG) == 1


def test_a_level_the_user_set_stays():
    env = {"XLA_FLAGS": f"{LEVEL_FLAG}=3 --xla_dump_to=/tmp/x"}
    use_compile_level(env)
    assert env == {"XLA_FLAGS": f"{LEVEL_FLAG}=3 --xla_dump_to=/tmp/x"}


def test_importing_the_package_puts_it_in_the_environment():
    """In a fresh process, where XLA_FLAGS sets nothing: the flags at hand
    when JAX's CPU backend starts, after the import."""
    code = (
        "import os, mirror_neurons, jax, jax.numpy as jnp; jnp.ones(2).block_until_ready();"
        " print(os.environ['XLA_FLAGS'])"
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True)  # fmt: skip
    assert out.stdout.strip() == f"{LEVEL_FLAG}={COMPILE_LEVEL}"
