"""``rtdpd completion SHELL``: a shell completion script generated from the parser itself (shtab)."""

from __future__ import annotations

import argparse

from rtdpd.cli.parser import EXIT_OK, Commands
from rtdpd.errors import RtdpdError


def add(sub: Commands) -> None:
    c = sub.add_parser(
        "completion",
        help="print a shell completion script",
        description="Print a completion script for the shell, generated from this command line (shtab).",
        epilog="examples:\n"
        "  rtdpd completion bash > ~/.local/share/bash-completion/completions/rtdpd\n"
        "  rtdpd completion zsh > ~/.zfunc/_rtdpd      # with fpath+=(~/.zfunc) before compinit in ~/.zshrc\n"
        "  rtdpd completion tcsh > ~/.rtdpd.tcsh       # and: source ~/.rtdpd.tcsh in ~/.tcshrc",
    )
    c.add_argument("shell", choices=("bash", "zsh", "tcsh"), help="the shell to complete for")
    c.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    try:
        import shtab
    except ImportError as exc:
        raise RtdpdError("shell completion needs shtab: pip install shtab") from exc
    from rtdpd.cli.root import build_parser  # the whole command line, as main parses it

    print(shtab.complete(build_parser(), shell=args.shell), end="")
    return EXIT_OK
