"""The command line, ``hydromodal …``: one module per command group.

``main.py`` holds the parser and the model/simulation/tuning commands, ``runtime.py``
the commands that run the rig (``modal``, ``free``, ``serve``, ``export``, ``frf``),
``ema.py`` the automatic modal test.
"""

from hydromodal.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
