"""``python -m snakectl`` is the same as the ``snakectl`` command."""

from snakectl.cli import main

raise SystemExit(main())
