"""``python -m servovalve``: same as the ``servovalve`` command."""

from .cli import main

main()
