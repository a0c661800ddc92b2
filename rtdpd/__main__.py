"""``python -m rtdpd`` is the ``rtdpd`` command."""

from rtdpd.cli import main

raise SystemExit(main())
