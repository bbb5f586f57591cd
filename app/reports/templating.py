"""The one Jinja environment of the reports and the pages, and text made safe to inline.

:func:`environment` loads the reports' templates (``app/reports/templates``) with the
filters and globals every template may use, registered here once: the filters ``num``,
``when`` and ``role`` (:mod:`app.reports.wording`), the globals ``csp_nonce``
(:func:`app.core.headers.csp_nonce`: the nonce of a ``<script>``) and the verdict wording
(``verdict_order``, ``verdict_rule``, ``verdict_k``, ``verdict_explanation``).
:func:`page_environment` is the same environment (its filters and globals shared, not
copied) loading another folder's templates: the pages' (:mod:`app.pages.router`).

Both reports extend ``report_base.html``, which inlines the report CSS and plotly.js:
:func:`render_report` renders one with them, each escaped for the element it is put in
(:func:`script_safe`, :func:`style_safe`), so the file opens offline and no text of the
bundle can end its element early.
"""

from __future__ import annotations

import re
from functools import lru_cache
from pathlib import Path
from typing import Any

from jinja2 import Environment, FileSystemLoader, select_autoescape
from markupsafe import Markup
from plotly.offline import get_plotlyjs

from app.core.headers import csp_nonce
from app.core.resources import static_dir, templates_dir
from app.reports.wording import (
    BASIS_WORDS,
    VERDICT_EXPLANATION,
    VERDICT_ORDER,
    format_number,
    format_time,
    role_word,
    verdict_rule,
)
from engine.screening import MARGINAL_K

__all__ = [
    "environment",
    "page_environment",
    "plotly_js",
    "render_report",
    "script_safe",
    "style_safe",
]

_SCRIPT_END = re.compile(r"</(script)", re.IGNORECASE)
_STYLE_END = re.compile(r"</(style)", re.IGNORECASE)


@lru_cache(maxsize=1)
def environment() -> Environment:
    """The reports' templates, with every filter and global of the templates.

    Blocks are trimmed (``trim_blocks``, ``lstrip_blocks``): a ``{% ... %}`` line leaves no
    blank line in the report. Templates named ``*.html`` are autoescaped.
    """
    env = Environment(
        loader=FileSystemLoader(str(templates_dir("app.reports"))),
        autoescape=select_autoescape(["html"]),
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["num"] = format_number
    env.filters["when"] = format_time
    env.filters["role"] = role_word
    env.globals["csp_nonce"] = csp_nonce  # <script nonce=...>: app.core.headers
    env.globals["verdict_order"] = VERDICT_ORDER
    env.globals["basis_words"] = BASIS_WORDS
    env.globals["verdict_rule"] = verdict_rule
    env.globals["verdict_k"] = MARGINAL_K
    env.globals["verdict_explanation"] = VERDICT_EXPLANATION
    return env


def page_environment(directory: Path) -> Environment:
    """:func:`environment` loading the templates in ``directory`` instead.

    The filters and globals are the same objects (a Jinja overlay), so one registered in
    :func:`environment` is there too. Blocks are not trimmed: the pages' templates put
    ``{% if %}`` inside lines of text, whose line breaks are the spaces between words.
    """
    return environment().overlay(
        loader=FileSystemLoader(str(directory)), trim_blocks=False, lstrip_blocks=False
    )


@lru_cache(maxsize=1)
def plotly_js() -> str:
    """The plotly.js bundle that ships inside the plotly package (never a CDN).

    Returns
    -------
    str
        The minified JavaScript (read once, then cached).
    """
    return str(get_plotlyjs())


def script_safe(js: str) -> str:
    """JavaScript that cannot end the inline ``<script>`` element it is put in.

    ``</script`` (in any case) becomes ``<\\/script``: the same text inside a JavaScript
    string or regular expression, and no end tag to the HTML parser.
    """
    return _SCRIPT_END.sub(r"<\\/\1", js)


def style_safe(css: str) -> str:
    """CSS that cannot end the inline ``<style>`` element it is put in.

    ``</style`` (in any case) becomes ``<\\/style``: in a CSS string or comment the
    backslash only escapes the ``/``, and the HTML parser sees no end tag.
    """
    return _STYLE_END.sub(r"<\\/\1", css)


def render_report(name: str, **context: Any) -> str:
    """A report template (one that extends ``report_base.html``) as a self-contained file.

    Parameters
    ----------
    name : str
        The template, e.g. ``"report.html"``.
    **context
        The template's variables; ``css`` (``static/report.css``) and ``plotly_js`` are
        added, each made safe for its element.

    Returns
    -------
    str
        The HTML document.
    """
    css = (static_dir() / "report.css").read_text()
    return (
        environment()
        .get_template(name)
        .render(
            css=Markup(style_safe(css)),
            plotly_js=Markup(script_safe(plotly_js())),
            **context,
        )
    )
