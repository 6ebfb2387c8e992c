import jax
import pytest

jax.config.update("jax_enable_x64", True)


@pytest.fixture(autouse=True)
def _strict_promotion():
    # float32 runs must stay float32: forbid silent dtype promotion inside tests
    with jax.numpy_dtype_promotion("standard"):
        yield
