"""Writes generated text (result tables, speed figures) between markers of a Markdown file."""

from __future__ import annotations

import re
from pathlib import Path


def _block(path: Path, name: str) -> tuple[str, re.Pattern]:
    """The file's text and the pattern of its block, or ValueError when it has none."""
    content = path.read_text()
    pattern = re.compile(rf"(<!-- {re.escape(name)}:begin -->\n).*?(<!-- {re.escape(name)}:end -->)", re.DOTALL)
    if not pattern.search(content):
        raise ValueError(f"{path}: no '<!-- {name}:begin -->' ... '<!-- {name}:end -->' block to fill")
    return content, pattern


def check_block(path, name: str) -> None:
    """Reads (never writes) the file: ValueError or OSError unless it has the block, before work that ends by filling it."""
    _block(Path(path), name)


def replace_block(path, name: str, text: str) -> None:
    """Puts text between `<!-- name:begin -->` and `<!-- name:end -->` in the file."""
    path = Path(path)
    content, pattern = _block(path, name)
    path.write_text(pattern.sub(lambda m: m.group(1) + text.rstrip("\n") + "\n" + m.group(2), content, count=1))
