"""The engine: virtual chair, haptics, control, safety and the loops (no web, no database).

Importing it first lets :mod:`drivers.native` decide whether the compiled hot path is used.
"""

from drivers.native import install as _install_native

_install_native()
