"""Writes generated text (result tables, speed figures) between markers of a Markdown file."""

from __future__ import annotations

import re
from pathlib import Path


def replace_block(path, name: str, text: str) -> None:
    """Puts text between `<!-- name:begin -->` and `<!-- name:end -->` in the file."""
    path = Path(path)
    content = path.read_text()
    pattern = re.compile(rf"(<!-- {re.escape(name)}:begin -->\n).*?(<!-- {re.escape(name)}:end -->)", re.DOTALL)
    if not pattern.search(content):
        raise ValueError(f"{path}: no '<!-- {name}:begin -->' ... '<!-- {name}:end -->' block to fill")
    path.write_text(pattern.sub(lambda m: m.group(1) + text.rstrip("\n") + "\n" + m.group(2), content, count=1))
