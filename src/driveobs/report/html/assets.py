"""The JavaScript and CSS a report inlines: KaTeX (vendored, fonts as ``data:`` URIs) and plotly.js.

Nothing is fetched at view time: every byte the page needs is in the one HTML file.
"""

from __future__ import annotations

import base64
import re
from functools import lru_cache
from importlib import resources

from ...errors import DriveObsError

KATEX_VERSION = "0.16.22"

_FONT_SRC = re.compile(r"src:url\(fonts/(KaTeX_[A-Za-z0-9_-]+)\.woff2\)[^;}]*")


def _vendor(name: str) -> bytes:
    return resources.files(__package__).joinpath("vendor", "katex", name).read_bytes()


@lru_cache(maxsize=1)
def katex_js() -> str:
    """KaTeX's minified JavaScript."""
    return _vendor("katex.min.js").decode("utf-8")


@lru_cache(maxsize=1)
def katex_css() -> str:
    """KaTeX's CSS with every font as a ``data:`` URI (woff2 only: every browser that runs plotly.js reads it)."""
    css = _vendor("katex.min.css").decode("utf-8")

    def inline(match: re.Match[str]) -> str:
        data = base64.b64encode(_vendor(f"fonts/{match.group(1)}.woff2")).decode("ascii")
        return f'src:url(data:font/woff2;base64,{data}) format("woff2")'

    out, n = _FONT_SRC.subn(inline, css)
    if n == 0 or "url(fonts/" in out:
        raise DriveObsError("the vendored KaTeX CSS has an unexpected form: its fonts cannot be inlined")
    return out


@lru_cache(maxsize=1)
def plotly_js() -> str:
    """plotly.js as shipped by the ``plotly`` Python package (the ``report`` extra)."""
    try:
        from plotly.offline import get_plotlyjs
    except ImportError:
        raise DriveObsError(
            "driveobs report needs the Python package 'plotly' (pip install 'driveobs[report]')"
        ) from None
    return str(get_plotlyjs())


def plotly_version() -> str:
    """The version of the ``plotly`` package whose plotly.js is embedded."""
    import plotly

    return str(plotly.__version__)
