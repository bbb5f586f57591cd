"""The lot page's bearing table, one page at a time: searched by serial, filtered by verdict,
sorted by any column over the whole lot, then cut into pages of a chosen size.

A lot of 10 000 bearings is 10 000 rows; a browser lays that out in seconds, and nobody
reads it whole. The server does the search, the filter and the sort on the rows of
:func:`app.reports.table.bearing_rows` (plain dicts, a few milliseconds for 10 000) and
sends one page with links to the others. The query is checked here, so a wrong page
number or page size is a 422 that says which values are allowed. The REST API's paged
results (``GET /lots/{code}/results/bearings``) are the same pages.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any
from urllib.parse import urlencode

from app.core.errors import Invalid
from app.reports.wording import VERDICT_ORDER

__all__ = [
    "DEFAULT_PAGE_SIZE",
    "MAX_PAGE_SIZE",
    "MIN_PAGE_SIZE",
    "PAGE_SIZES",
    "SORT_COLUMNS",
    "TableQuery",
    "table_page",
    "table_query",
]

PAGE_SIZES = (50, 100, 200, 500)
"""The page sizes the table's form offers."""
DEFAULT_PAGE_SIZE = 100
MIN_PAGE_SIZE = 10
MAX_PAGE_SIZE = 500
"""Bounds of ``size``: 500 rows still lay out in well under a second."""
MAX_QUERY_CHARS = 100

SORT_COLUMNS: dict[str, str] = {
    "serial": "text",
    "role": "text",
    "ratio": "num",
    "ratio_uncertainty": "num",
    "ratio_verdict": "text",
    "stiffness_factor": "num",
    "stiffness_verdict": "text",
    "verdict": "text",
    "rms_ref": "num",
    "rms_fault": "num",
    "recordings": "num",
}
"""Sortable column -> how it sorts (numbers or text; blanks last either way)."""


@dataclass(frozen=True)
class TableQuery:
    """What the table shows: ``q`` (part of a serial, any case), ``verdict`` (one of
    :data:`app.reports.wording.VERDICT_ORDER` or None for all), ``sort`` (a key of
    :data:`SORT_COLUMNS` or None for the screening's order), ``order`` (``asc``/``desc``),
    ``page`` (from 1) and ``size`` (rows a page)."""

    q: str = ""
    verdict: str | None = None
    sort: str | None = None
    order: str = "asc"
    page: int = 1
    size: int = DEFAULT_PAGE_SIZE

    def params(self, **changes: Any) -> str:
        """This query with ``changes`` as a URL query string (``?...``; defaults left out)."""
        q = replace(self, **changes)
        pairs = [
            ("q", q.q),
            ("verdict", q.verdict or ""),
            ("sort", q.sort or ""),
            ("order", q.order if q.sort and q.order != "asc" else ""),
            ("page", str(q.page) if q.page != 1 else ""),
            ("size", str(q.size) if q.size != DEFAULT_PAGE_SIZE else ""),
        ]
        kept = [(k, v) for k, v in pairs if v]
        return f"?{urlencode(kept)}#bearings" if kept else "?#bearings"


def table_query(
    q: str | None = None,
    verdict: str | None = None,
    sort: str | None = None,
    order: str | None = None,
    page: int | None = None,
    size: int | None = None,
) -> TableQuery:
    """The table's query from the page's URL parameters (422 naming a wrong one).

    Parameters
    ----------
    q : str, optional
        Part of a serial (at most :data:`MAX_QUERY_CHARS` characters).
    verdict : str, optional
        ``pass``, ``fail``, ``marginal`` or ``incomplete``; empty for all.
    sort : str, optional
        A key of :data:`SORT_COLUMNS`; empty for the screening's order.
    order : str, optional
        ``asc`` (default) or ``desc``.
    page : int, optional
        From 1 (default 1).
    size : int, optional
        Rows a page, :data:`MIN_PAGE_SIZE` to :data:`MAX_PAGE_SIZE` (default
        :data:`DEFAULT_PAGE_SIZE`).

    Returns
    -------
    TableQuery
        The checked query.
    """
    text = (q or "").strip()
    if len(text) > MAX_QUERY_CHARS:
        raise Invalid(f"q: a serial to look for has at most {MAX_QUERY_CHARS} characters")
    if verdict and verdict not in VERDICT_ORDER:
        raise Invalid(f"verdict {verdict!r} is not one of {', '.join(VERDICT_ORDER)} (or empty)")
    if sort and sort not in SORT_COLUMNS:
        raise Invalid(f"sort {sort!r} is not a column: use one of {', '.join(SORT_COLUMNS)}")
    if order and order not in ("asc", "desc"):
        raise Invalid(f"order {order!r}: use asc or desc")
    if page is not None and page < 1:
        raise Invalid(f"page {page}: pages are numbered from 1")
    if size is not None and not MIN_PAGE_SIZE <= size <= MAX_PAGE_SIZE:
        raise Invalid(
            f"size {size}: a page holds {MIN_PAGE_SIZE} to {MAX_PAGE_SIZE} bearings "
            f"(default {DEFAULT_PAGE_SIZE})"
        )
    return TableQuery(
        q=text,
        verdict=verdict or None,
        sort=sort or None,
        order=order or "asc",
        page=page or 1,
        size=size or DEFAULT_PAGE_SIZE,
    )


def _sorted(rows: list[Mapping[str, Any]], key: str, descending: bool) -> list[Mapping[str, Any]]:
    """Rows by ``key``, numbers or text (any case), blanks last whichever way."""
    numeric = SORT_COLUMNS[key] == "num"
    blank = [r for r in rows if r.get(key) is None or r.get(key) == ""]
    filled = [r for r in rows if not (r.get(key) is None or r.get(key) == "")]
    if numeric:
        filled.sort(key=lambda r: float(r[key]), reverse=descending)
    else:
        filled.sort(key=lambda r: str(r[key]).lower(), reverse=descending)
    return filled + blank


def table_page(rows: Sequence[Mapping[str, Any]], query: TableQuery) -> dict[str, Any]:
    """One page of the table, and what its header, counts and links need.

    Parameters
    ----------
    rows : sequence of dict
        Every row of the lot (:func:`app.reports.table.bearing_rows`), in the screening's
        order.
    query : TableQuery
        What to show (:func:`table_query`); a page past the last is a 422.

    Returns
    -------
    dict
        ``rows`` (this page's), ``total`` (the lot's rows), ``matched`` (after the search
        and the filter), ``page``, ``pages`` (at least 1), ``size``, ``first`` and ``last``
        (1-based positions of this page's rows among the matched, 0 when none), ``whole``
        (every matched row is on this page), ``query``, ``links`` (``first``, ``prev``,
        ``next``, ``last``: query strings or None), ``nearby`` (``(number, query string)``
        of the pages around this one) and ``sort_links`` (column -> query string that sorts
        by it, the other way round when it is the current sort).
    """
    needle = query.q.lower()
    matched = [
        r
        for r in rows
        if (not needle or needle in str(r.get("serial") or "").lower())
        and (query.verdict is None or r.get("verdict") == query.verdict)
    ]
    if query.sort is not None:
        matched = _sorted(matched, query.sort, query.order == "desc")
    pages = max(1, math.ceil(len(matched) / query.size))
    if query.page > pages:
        raise Invalid(
            f"page {query.page}: {len(matched)} bearings match, {pages} page"
            f"{'s' if pages != 1 else ''} of {query.size}; ask for page 1 to {pages}"
        )
    start = (query.page - 1) * query.size
    shown = matched[start : start + query.size]
    window = range(max(1, query.page - 3), min(pages, query.page + 3) + 1)

    def link(page: int) -> str | None:
        return query.params(page=page) if page != query.page and 1 <= page <= pages else None

    sort_links = {
        col: query.params(
            sort=col,
            order="desc" if query.sort == col and query.order == "asc" else "asc",
            page=1,
        )
        for col in SORT_COLUMNS
    }
    return {
        "rows": shown,
        "total": len(rows),
        "matched": len(matched),
        "page": query.page,
        "pages": pages,
        "size": query.size,
        "first": start + 1 if shown else 0,
        "last": start + len(shown),
        "whole": pages == 1,
        "query": query,
        "links": {
            "first": link(1),
            "prev": link(query.page - 1),
            "next": link(query.page + 1),
            "last": link(pages),
        },
        "nearby": [(n, query.params(page=n)) for n in window],
        "sort_links": sort_links,
        "page_sizes": sorted({*PAGE_SIZES, query.size}),
        "verdicts": VERDICT_ORDER,
    }
