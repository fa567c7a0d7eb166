"""Rig backends behind one interface, opened by name.

``open_driver("sim")`` builds the simulated rig; other backends register a factory with
:func:`register_driver`. Backends are imported only when opened, so using one never pulls in
another's dependencies.
"""

from __future__ import annotations

from drivers.native import install as _install_native

_install_native()  # before any compiled module can be imported (drivers/native.py)

from collections.abc import Callable  # noqa: E402
from typing import Any  # noqa: E402

from drivers.base import RigDriver  # noqa: E402

DriverFactory = Callable[..., RigDriver]

_FACTORIES: dict[str, DriverFactory] = {}


def register_driver(name: str, factory: DriverFactory) -> None:
    """Make ``open_driver(name, **kwargs)`` call ``factory(**kwargs)``."""
    _FACTORIES[name] = factory


def driver_names() -> list[str]:
    """Names :func:`open_driver` accepts."""
    return sorted(_FACTORIES)


def open_driver(name: str, **kwargs: Any) -> RigDriver:
    """Open the rig backend ``name``; unknown names raise ``ValueError`` listing the known."""
    factory = _FACTORIES.get(name)
    if factory is None:
        raise ValueError(f"unknown driver {name!r}; known: {', '.join(driver_names())}")
    return factory(**kwargs)


def _open_sim(**kwargs: Any) -> RigDriver:
    """``open_driver("sim", config=SimRigConfig(...))`` or ``open_driver("sim", seed=3, ...)``."""
    from drivers.sim import SimRigConfig, SimRigDriver

    config = kwargs.pop("config", None)
    if config is None:
        config = SimRigConfig(**kwargs)
    elif kwargs:
        raise ValueError("open_driver('sim'): pass either config= or config fields, not both")
    return SimRigDriver(config)


def _open_serial(**kwargs: Any) -> RigDriver:
    """``open_driver("serial", url="/dev/ttyACM0", actuator_count=2, ...)``."""
    from drivers.serial import SerialRigDriver

    if "url" not in kwargs:
        raise ValueError("open_driver('serial'): url= is required (a port path or pyserial URL)")
    return SerialRigDriver(**kwargs)


register_driver("sim", _open_sim)
register_driver("serial", _open_serial)
