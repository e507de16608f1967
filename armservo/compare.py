"""``armservo compare``: one rig, several controllers (placeholder, being written)."""

from __future__ import annotations

import argparse

__all__ = ["add_arguments", "command"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``armservo compare``."""
    p.add_argument("scenario")


def command(args: argparse.Namespace) -> int:
    """Run ``armservo compare``."""
    raise NotImplementedError
