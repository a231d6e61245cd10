"""How the scripts answer bad input: argparse types for numbers, usage errors (exit 2) for values checked
after parsing, and one line naming the problem, never a traceback, for an error met while working (exit 1).

    parser.add_argument("--laps", type=cli_errors.positive_int)
    args = parser.parse_args(argv)
    with cli_errors.usage(parser):       # before any work and before any file is written
        load_course(args.track)
    ...
    if __name__ == "__main__":
        cli_errors.run(main)
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

from f1tenth_mj.assets import MAPS_ENV

INTERRUPTED = 130
"""Exit status after Ctrl-C (128 + SIGINT), as a shell reports it."""


def _number(kind: type, text: str, least, strict: bool):
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, got {text!r}") from None
    if not (value > least if strict else value >= least):  # NaN fails this too
        raise argparse.ArgumentTypeError(f"must be {'>' if strict else '>='} {least}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return _number(int, text, 1, strict=False)


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0 (seeds, episode indices)."""
    return _number(int, text, 0, strict=False)


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    value = _number(float, text, 0.0, strict=True)
    if value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def json_object(text: str) -> dict:
    """argparse type: a JSON object (preset changes)."""
    try:
        value = json.loads(text)
    except ValueError:
        value = None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"not a JSON object: {text!r}")
    return value


def existing_folder(text: str) -> Path:
    """argparse type: a folder that exists."""
    if not Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"no such folder: {text!r}")
    return Path(text)


def add_maps_dir_flag(parser: argparse.ArgumentParser) -> None:
    """Adds --maps-dir: the folder in which --track NAME finds the user's map NAME/NAME_map.yaml or NAME/NAME.yaml."""
    parser.add_argument("--maps-dir", type=existing_folder, default=None,
                        help=f"folder of your maps: --track NAME is DIR/NAME/NAME_map.yaml or DIR/NAME/NAME.yaml "
                             f"(also searched: the folders in ${MAPS_ENV})")


def one_line(error: BaseException) -> str:
    """The message of an error on one line (a YAML parser's message spans several)."""
    return " ".join(str(error).split()) or type(error).__name__


@contextlib.contextmanager
def usage(parser: argparse.ArgumentParser) -> Iterator[None]:
    """Turns a ValueError or OSError raised while checking the command line's values into a usage error."""
    try:
        yield
    except (ValueError, OSError) as error:
        parser.error(one_line(error))


def check_output_file(path, force: bool) -> None:
    """Refuses an output file that exists (unless `force`), names a folder, or lies where nothing can be written."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path} is a folder, not a file name")
    if path.exists() and not force:
        raise ValueError(f"{path} already exists; pass --force to replace it")
    check_writable(path.parent)


def check_writable(folder) -> None:
    """Refuses a folder that cannot be made or written: the nearest existing one above it must be writable."""
    folder = Path(folder).absolute()
    existing = next(p for p in (folder, *folder.parents) if p.exists())
    if not existing.is_dir():
        raise ValueError(f"cannot write into {folder}: {existing} is a file")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"cannot write into {folder}: {existing} is not writable")


def run(main: Callable[[list[str] | None], object], argv: list[str] | None = None) -> None:
    """Runs a script's `main(argv)`: a ValueError or OSError ends the process with one line `script: message`
    (exit 1), Ctrl-C with one line (exit 130; the KeyboardInterrupt's message, if any, says what was kept)."""
    prog = Path(main.__code__.co_filename).name
    try:
        main(argv)
    except BaseException as error:
        interrupt = _interrupt_behind(error)
        if interrupt is not None:
            print(f"{prog}: interrupted{': ' + one_line(interrupt) if str(interrupt) else ''}", file=sys.stderr)
            sys.exit(INTERRUPTED)
        if isinstance(error, (ValueError, OSError)):
            sys.exit(f"{prog}: {one_line(error)}")
        raise


def _interrupt_behind(error: BaseException) -> KeyboardInterrupt | None:
    """The KeyboardInterrupt that `error` is or was raised while handling, if any: a library's clean-up that fails
    on Ctrl-C (tensordict's `to_module` context, inside TorchRL's TD3 loss, raises a RuntimeError) is still Ctrl-C."""
    seen = set()
    while error is not None and id(error) not in seen:
        if isinstance(error, KeyboardInterrupt):
            return error
        seen.add(id(error))
        error = error.__context__
    return None
