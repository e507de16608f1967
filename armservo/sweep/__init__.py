"""``armservo sweep``: many runs from a TOML spec (placeholder, being written)."""

from __future__ import annotations

import argparse

__all__ = ["add_arguments", "command"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``armservo sweep``."""
    p.add_argument("spec")


def command(args: argparse.Namespace) -> int:
    """Run ``armservo sweep``."""
    raise NotImplementedError
