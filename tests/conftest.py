import os

# Tests run on CPU; keep XLA from grabbing every core's worth of threads per process.
os.environ.setdefault("JAX_PLATFORMS", "cpu")

# One persistent XLA compilation cache for every process of a test run: the xdist workers
# and the subprocesses that the CLI, installed-wheel and notebook tests start inherit it.
# Many tests fly the same program (the same loop, horizon and batch) through jit wrappers
# of their own, which JAX's in-memory caches, keyed by the wrapper, compile again; the
# persistent cache is keyed by the program itself. A cached program is the program XLA
# compiles, so results are the same to the bit.
os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR",
    os.path.join(__import__("tempfile").gettempdir(), "jaxfc-tests-xla-cache"),
)

# jaxfc sets its XLA option when imported, before JAX starts its backend: import it first,
# so the tests run what users run (jaxfc.xla_setup).
import jaxfc  # noqa: E402, F401, I001

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def vehicle():
    from jaxfc.config import load_vehicle_cached, resolve_vehicle_path

    return load_vehicle_cached(str(resolve_vehicle_path("slv_generic")))


@pytest.fixture(scope="session")
def root():
    return ROOT
