"""Text from outside (a submission's name) escaped for each output it reaches: Markdown table
cells, CSV cells, figure legends. HTML is escaped where the page is built (``html.escape``);
file names never carry a name (a submission's file names are its slug, ``[a-z0-9_]``).
"""

from __future__ import annotations

import re

import pandas as pd

__all__ = ["md_text", "md_label", "csv_cells", "legend_text", "SUBMITTED"]

SUBMITTED = " [submitted]"  # the mark the tables put after a submitted row's name

# GitHub-flavoured Markdown: every ASCII punctuation character may be backslash-escaped; these
# are the ones that open formatting, links, HTML or a new table cell
_MD_SPECIAL = re.compile(r"([\\`*_\[\]<>|~#!])")
_FORMULA_START = ("=", "+", "-", "@", "\t", "\r")
_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")


def md_text(text: str) -> str:
    r"""``text`` as literal text of a Markdown table cell: line breaks become spaces, markup
    characters are backslash-escaped and ``&`` starts no entity.

    >>> md_text("a|b <script>*x*</script>\nc")
    'a\\|b \\<script\\>\\*x\\*\\</script\\> c'
    """
    one_line = re.sub(r"[\r\n\t\v\f]+", " ", str(text))
    return _MD_SPECIAL.sub(r"\\\1", one_line).replace("&", "&amp;")


def md_label(label: str) -> str:
    r"""A row's label for a Markdown cell: :func:`md_text` of the name, with the tables' own
    ``[submitted]`` mark kept as it is.

    >>> md_label("<b>Mine</b> [submitted]")
    '\\<b\\>Mine\\</b\\> [submitted]'
    """
    if label.endswith(SUBMITTED):
        return md_text(label[:-len(SUBMITTED)]) + SUBMITTED
    return md_text(label)


def _cell(v: object) -> object:
    if isinstance(v, str) and v.startswith(_FORMULA_START) and not _NUMBER.fullmatch(v):
        return "'" + v  # a spreadsheet reads it as text, not as a formula (OWASP)
    return v


def csv_cells(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` with every text cell that a spreadsheet would run as a formula (starting with
    ``= + - @`` or a tab / carriage return, and not a number) prefixed with ``'``.

    >>> csv_cells(pd.DataFrame({"m": ["=HYPERLINK(1)", "-3.5", "ok"]}))["m"].tolist()
    ["'=HYPERLINK(1)", '-3.5', 'ok']
    """
    text = [c for c in df.columns if not pd.api.types.is_numeric_dtype(df[c])]
    if not text:
        return df
    out = df.copy()
    for c in text:
        out[c] = out[c].map(_cell)
    return out


def legend_text(text: str) -> str:
    r"""``text`` for a matplotlib legend: ``$`` (mathtext) escaped, one line.

    >>> legend_text("a $x$ b")
    'a \\$x\\$ b'
    """
    return re.sub(r"[\r\n\t\v\f]+", " ", str(text)).replace("$", r"\$")
