"""The `f1tenth-mj` command: `f1tenth-mj COMMAND ARGS...` runs scripts/COMMAND.py with ARGS, as python would.

The scripts stay the entry points (thin, read top to bottom); this only finds them in the checkout the package
is installed from (`pip install -e .`), and is the one place the library reaches into scripts/. Also the help
formatter every script's parser uses.
"""

from __future__ import annotations

import argparse
import ast
import runpy
import sys
from pathlib import Path

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
"""The checkout's scripts/ folder."""

COMMANDS = {
    "train": "train.py",
    "evaluate": "evaluate.py",
    "render": "render.py",
    "build-track": "build_track.py",
    "reproduce": "reproduce.py",
    "bench": "bench.py",
    "sim2real": "sim2real.py",
    "make-tracks": "make_tracks.py",
    "bench-train": "bench_train.py",
    "bench-raceline": "bench_raceline.py",
    "learning-curve": "learning_curve.py",
    "paper-agents": "paper_agents.py",
    "avoidability": "avoidability.py",
    "compare": "compare.py",
    "crash-sites": "crash_sites.py",
}
"""Command name: script file in scripts/."""


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps a description's layout and ends each option's help with its default, where it has one to show."""

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        # By identity: a default of 0 is worth showing, False (a flag left off) and None (unset) are not.
        if not action.option_strings or any(default is v for v in (None, False, argparse.SUPPRESS)) \
                or default in ([], ()) or "default" in text.lower():
            return text
        shown = " ".join(map(str, default)) if isinstance(default, (list, tuple)) else str(default)
        return f"{text} (default: {shown.replace('%', '%%')})"


def _summary(script: Path) -> str:
    """The first line of a script's docstring, read without running it."""
    docstring = ast.get_docstring(ast.parse(script.read_text())) or ""
    return docstring.splitlines()[0] if docstring else ""


def main(argv=None) -> None:
    """Runs the script of the command named first in argv (default sys.argv[1:]) with the rest of argv."""
    commands = "\n".join(f"  {name:12s} {_summary(SCRIPTS / script)}" for name, script in COMMANDS.items()
                         if (SCRIPTS / script).is_file())
    parser = argparse.ArgumentParser(
        prog="f1tenth-mj", formatter_class=HelpFormatter, description=__doc__.splitlines()[0],
        epilog=f"commands:\n{commands}\n\n`f1tenth-mj COMMAND --help` shows a command's own options.",
    )
    parser.add_argument("command", choices=COMMANDS, metavar="COMMAND", help="one of: " + ", ".join(COMMANDS))
    parser.add_argument("args", nargs=argparse.REMAINDER, help="the command's arguments")
    args = parser.parse_args(argv)
    script = SCRIPTS / COMMANDS[args.command]
    if not script.is_file():
        parser.exit(2, f"f1tenth-mj: {script} not found: the commands run the scripts of the checkout, so install "
                       "the package from one with `pip install -e CHECKOUT`\n")
    saved = sys.argv
    sys.argv = [f"f1tenth-mj {args.command}", *args.args]
    try:
        runpy.run_path(str(script), run_name="__main__")
    finally:
        sys.argv = saved


if __name__ == "__main__":
    main()
