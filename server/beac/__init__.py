"""BEAC console: a virtual Boeing Electronic Analog Computer.

The numeric core lives in :mod:`beac.engine` and knows nothing of the web
layer; the console server, reports and batch runs are built on top of it.
"""

__version__ = "0.1.0"
