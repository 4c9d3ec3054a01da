from pathlib import Path

import pytest


import os

from onboard.fielddata import PACKAGED_DATA_DIR

# The suite runs on the ICEX20 files shipped in the package, also in the commands it starts: an outside folder
# named by $VO_DATA_DIR must not change what the tests check.
os.environ.pop("VO_DATA_DIR", None)


@pytest.fixture(scope="session")
def data_dir() -> Path:
    if not (PACKAGED_DATA_DIR / "modem_events.csv").is_file():
        pytest.fail(f"the packaged ICEX20 data is missing from {PACKAGED_DATA_DIR}")
    return PACKAGED_DATA_DIR


# Property tests draw the same examples on every run, so a CI failure reproduces on any machine.
from hypothesis import settings  # noqa: E402

settings.register_profile("seeded", derandomize=True, deadline=None)
settings.load_profile("seeded")


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels():
    """Compile every numba kernel into its on-disk cache (or load it from there) before any test runs: a bare `pytest`
    in a fresh clone, without `vo warmup` first, would otherwise compile them inside a hardware-in-the-loop test's
    timeout, in that test's process or in the hwsim and daemon processes it starts (they share the disk cache)."""
    import contextlib
    import io

    import vocli

    with contextlib.redirect_stdout(io.StringIO()):
        assert vocli.main(["warmup"]) == 0


def pytest_addoption(parser):
    parser.addoption("--modem-port", metavar="DEVICE",
                     help="run the modem tests (tests/test_modem_port.py) against the Micro-Modem on DEVICE, e.g."
                          " /dev/ttyUSB0 at 19200 baud, instead of a pty of hwsim's (it transmits: put its transducer"
                          " in water, or in a bucket)")


@pytest.fixture
def modem_port(request):
    """(device, simulator or None): the real Micro-Modem's port given with --modem-port, else hwsim's `alpha` node of
    tests/scenarios/pair.toml on a pty, so the same tests run in every suite and, where one is attached, on hardware."""
    device = request.config.getoption("--modem-port")
    if device:
        yield device, None
        return
    from hil import running

    with running("pair.toml", speed=5.0) as sim:
        yield sim.port_map()["alpha"]["link"], sim
