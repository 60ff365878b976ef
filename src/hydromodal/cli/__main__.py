"""``python -m hydromodal.cli``: the command line."""

import sys

from hydromodal.cli.main import main

sys.exit(main())
