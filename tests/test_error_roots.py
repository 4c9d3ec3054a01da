"""One root error per package, and `vo` prints only those (and unreadable files) as one line: anything else is a bug."""

import importlib
import inspect
import pkgutil

import pytest

import vocli
from codec.errors import WireError
from hwsim.errors import HwsimError
from onboard.errors import OnboardError
from onboard.modem import LocalProtocolError
from topside.errors import TopsideError

ROOTS = {"codec": WireError, "onboard": OnboardError, "topside": TopsideError, "hwsim": HwsimError}
# Defined as exceptions on purpose outside the roots: a state machine used wrongly is our bug (traceback), and two
# classes are control flow inside one module, never raised out of it.
OUTSIDE = {"onboard.modem.errors.LocalProtocolError", "onboard.daemon.keeper._Reject", "topside.console.errors.Quit"}


def _exception_classes(package: str):
    root = importlib.import_module(package)
    for info in pkgutil.walk_packages(root.__path__, prefix=f"{package}."):
        try:
            module = importlib.import_module(info.name)
        except ModuleNotFoundError:  # an optional extra (rbr, dask) that this install lacks
            continue
        for _, value in inspect.getmembers(module, inspect.isclass):
            if issubclass(value, Exception) and not issubclass(value, Warning) and value.__module__ == module.__name__:
                yield value


@pytest.mark.parametrize("package", sorted(ROOTS))
def test_every_exception_a_package_defines_is_under_its_one_root(package):
    classes = list(_exception_classes(package))
    assert classes, package
    stray = [f"{c.__module__}.{c.__qualname__}" for c in classes
             if not issubclass(c, ROOTS[package]) and f"{c.__module__}.{c.__qualname__}" not in OUTSIDE]
    assert stray == []
    others = [root for name, root in ROOTS.items() if name != package]
    assert not any(issubclass(c, tuple(others)) for c in classes)


def test_vo_takes_the_roots_and_unreadable_files_as_the_users_and_anything_else_as_a_bug():
    from onboard.daemon.config import ConfigError
    from topside.eof import BuildConfigError

    assert vocli._is_project_error(ConfigError("vehicle.toml", "[modem] device", "missing"))
    assert vocli._is_project_error(BuildConfigError("levels", [1.0], "need at least 2 depth levels"))
    assert vocli._is_project_error(FileNotFoundError("cast.cnv"))
    assert not vocli._is_project_error(LocalProtocolError("send() before the handshake"))
    assert not vocli._is_project_error(KeyError("weights"))
