import os

# JAX's persistent compilation cache: programs compiled once (also by the CLI's and the
# workers' subprocesses, which inherit the variable) are reused for the rest of the run
# and by the next one. Set JAX_COMPILATION_CACHE_DIR to choose the folder.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR",
                      os.path.join(os.path.dirname(__file__), "..", ".jax-cache"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.1")

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)


@pytest.fixture(autouse=True)
def _strict_promotion():
    # float32 runs must stay float32: forbid silent dtype promotion inside tests
    with jax.numpy_dtype_promotion("standard"):
        yield
