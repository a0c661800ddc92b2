"""The ``rtdpd`` command line: a module per command family, each shared option defined once.

- :mod:`~rtdpd.cli.root`: the parser's root and :func:`main` (every failure one line, exit 1 or 2);
- :mod:`~rtdpd.cli.parser`, :mod:`~rtdpd.cli.values`, :mod:`~rtdpd.cli.options`: the parser, the
  argument types and the options several commands share (--config/--airframe, --lambda, --json,
  --plot, --socket, ...);
- the families: :mod:`~rtdpd.cli.plan`, :mod:`~rtdpd.cli.simulate`, :mod:`~rtdpd.cli.sim_vehicle`,
  :mod:`~rtdpd.cli.serve` (serve, demo), :mod:`~rtdpd.cli.mission` (mission, gripper),
  :mod:`~rtdpd.cli.status`, :mod:`~rtdpd.cli.logs` (plot), :mod:`~rtdpd.cli.calibrate`,
  :mod:`~rtdpd.cli.completion`; the daemon's clients send through :func:`rtdpd.cli.client.ask`.

Importing it loads nothing heavy (numpy, mavsdk, the planner, the daemon): each command imports
what it needs when it runs, so ``rtdpd status`` starts fast.
"""

from rtdpd.cli.options import LAMBDA_MEANING
from rtdpd.cli.parser import EXIT_FAILED, EXIT_OK, EXIT_USAGE
from rtdpd.cli.root import build_parser, main

__all__ = ["EXIT_FAILED", "EXIT_OK", "EXIT_USAGE", "LAMBDA_MEANING", "build_parser", "main"]
