"""Write the README's generated option lists from the options table.

- ``<!-- commands:start -->`` ... ``<!-- commands:end -->`` ("## Command line"): the
  synopsis of every subcommand, from :func:`armservo.cli.build_parser`;
- ``<!-- sweep-options:start -->`` ... ``<!-- sweep-options:end -->`` ("## Sweeps"): the
  run options a sweep spec can fix or vary (:func:`armservo.options.sweep_option_list`).

``python scripts/readme_options.py`` rewrites README.md; ``--check`` exits 1 if it is stale.
"""

from __future__ import annotations

import argparse
import re
import sys
import textwrap
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def commands_block() -> str:
    """The ``text`` code block of every subcommand's synopsis."""
    from armservo.cli import build_parser
    from armservo.options import COMPARE, RUN, options_for
    from armservo.run_parser import synopsis

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    helps = {c.dest: c.help for c in sub._choices_actions}
    shared = [o.flag for o in options_for(RUN, COMPARE)]
    lines = []
    for name, p in sub.choices.items():
        head = f"armservo {name}"
        if name == "compare":
            lines += synopsis(p, head, skip=tuple(shared))
            lines += [" " * 22 + f"[{shared[0]} ... {shared[-1]} NAME=VALUE] (the run options "
                      "of run from", " " * 22 + f"{shared[0]} to {shared[-1]}, the same for "
                      "every controller)"]
        elif len(p._actions) > 1:
            lines += synopsis(p, head)
        else:
            lines.append(f"{head:40s} # {helps[name]}")
    return "```text\n" + "\n".join(lines) + "\n```"


def sweep_block() -> str:
    """The sentence of the sweep's options, wrapped."""
    from armservo.options import sweep_option_list

    return textwrap.fill(sweep_option_list(), 88)


def render(text: str) -> str:
    """``text`` (the README) with its generated blocks rewritten."""
    for key, block in (("commands", commands_block()), ("sweep-options", sweep_block())):
        pat = re.compile(rf"(<!-- {key}:start -->\n).*?(\n<!-- {key}:end -->)", re.S)
        if not pat.search(text):
            raise SystemExit(f"README.md has no <!-- {key}:start/end --> markers")
        text = pat.sub(lambda m, b=block: m.group(1) + b + m.group(2), text)
    return text


def main(argv: list[str] | None = None) -> int:
    args = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args.add_argument("--check", action="store_true", help="exit 1 if README.md is stale")
    check = args.parse_args(argv).check
    old = README.read_text()
    new = render(old)
    if check:
        if new != old:
            print("README.md is stale: run python scripts/readme_options.py", file=sys.stderr)
            return 1
        return 0
    README.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
