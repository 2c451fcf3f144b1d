"""``python -m densesumo``: the ``densesumo`` command."""

import sys

from densesumo.cli import main

sys.exit(main())
