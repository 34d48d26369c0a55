"""flickctl: a job runner for a dynamic scoop-and-flick cell (Ahn et al., scoop-and-flick manipulation).

The library API lives in :mod:`flickctl.api`; the command line in :mod:`flickctl.cli` is a thin layer over it.
"""

__version__ = "0.1.0"
