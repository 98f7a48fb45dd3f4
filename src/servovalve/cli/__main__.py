"""``python -m servovalve.cli``: same as the ``servovalve`` command."""

from . import main

main()
