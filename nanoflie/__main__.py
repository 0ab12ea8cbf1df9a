"""``python -m nanoflie``: the ``nanoflie`` command line."""

from nanoflie.commands.cli import main

raise SystemExit(main())
