"""The lot page's bearing table a page at a time: the query's bounds, the search, the filter,
the sort over the whole lot and the pages (no server: plain rows); a big lot's per-bearing
figures drawn as boxes per group."""

from __future__ import annotations

from typing import Any

import pytest

from app.core.errors import Invalid
from app.reports.aggregates import MAX_FIGURE_POINTS, lot_figures
from app.reports.bearing_table import (
    DEFAULT_PAGE_SIZE,
    MAX_PAGE_SIZE,
    MIN_PAGE_SIZE,
    TableQuery,
    table_page,
    table_query,
)


def _rows(n: int) -> list[dict[str, Any]]:
    verdicts = ("pass", "fail", "marginal", "incomplete")
    return [
        {
            "serial": f"S{i:04d}",
            "role": "unknown",
            "verdict": verdicts[i % 4],
            "ratio": None if i % 4 == 3 else 1.0 + ((i * 37) % 101) / 100,
            "recordings": 36,
        }
        for i in range(n)
    ]


@pytest.mark.parametrize(
    ("params", "says"),
    [
        ({"page": 0}, "pages are numbered from 1"),
        ({"size": MIN_PAGE_SIZE - 1}, f"{MIN_PAGE_SIZE} to {MAX_PAGE_SIZE}"),
        ({"size": MAX_PAGE_SIZE + 1}, f"{MIN_PAGE_SIZE} to {MAX_PAGE_SIZE}"),
        ({"verdict": "ok"}, "pass, marginal, fail, incomplete"),
        ({"sort": "colour"}, "use one of serial"),
        ({"order": "up"}, "use asc or desc"),
        ({"q": "x" * 101}, "at most 100 characters"),
    ],
)
def test_a_query_out_of_bounds_is_a_422_that_names_the_bounds(
    params: dict[str, Any], says: str
) -> None:
    with pytest.raises(Invalid) as err:
        table_query(**params)
    assert err.value.status_code == 422 and says in err.value.detail


def test_defaults_and_a_page_past_the_last() -> None:
    q = table_query()
    assert (q.page, q.size, q.sort, q.verdict, q.q) == (1, DEFAULT_PAGE_SIZE, None, None, "")
    t = table_page(_rows(250), table_query(page=3))
    assert (t["matched"], t["pages"], t["first"], t["last"]) == (250, 3, 201, 250)
    assert t["links"]["next"] is None and t["links"]["prev"] == "?page=2#bearings"
    with pytest.raises(Invalid, match=r"page 4: 250 bearings match, 3 pages of 100; ask for"):
        table_page(_rows(250), table_query(page=4))
    empty = table_page([], TableQuery())  # no bearing: page 1 of 1, empty
    assert (empty["pages"], empty["first"], empty["last"], empty["rows"]) == (1, 0, 0, [])


def test_search_filter_and_sort_cover_the_whole_lot_before_the_page() -> None:
    rows = _rows(1000)
    fails = table_page(rows, table_query(verdict="fail", sort="ratio", order="desc", size=50))
    assert fails["matched"] == 250 and fails["pages"] == 5 and len(fails["rows"]) == 50
    all_fail = sorted((r["ratio"] for r in rows if r["verdict"] == "fail"), reverse=True)
    assert [r["ratio"] for r in fails["rows"]] == all_fail[:50]
    # Blanks last whichever way.
    asc = table_page(rows, table_query(sort="ratio", size=500, page=2))["rows"]
    assert asc[-1]["ratio"] is None and asc[0]["ratio"] is not None
    # Part of a serial, any case.
    hit = table_page(rows, table_query(q="s012"))
    assert [r["serial"] for r in hit["rows"]] == [f"S012{i}" for i in range(10)]
    # A header's link sorts by its column, the other way when it is the sort already.
    assert fails["sort_links"]["ratio"] == "?verdict=fail&sort=ratio&size=50#bearings"
    assert "order=desc" in table_page(rows, table_query(sort="serial"))["sort_links"]["serial"]
    # The links keep the query and change the page.
    assert fails["links"]["next"] == "?verdict=fail&sort=ratio&order=desc&page=2&size=50#bearings"


def test_a_big_lots_per_bearing_figures_are_boxes_per_group() -> None:
    def lot(n: int) -> dict[str, Any]:
        bearings = [
            {
                "serial": f"S{i:05d}",
                "role": "unknown",
                "grease_fraction": None,
                "ratio": 0.8 + (i % 50) / 100,
                "verdict": "pass" if i % 50 > 20 else "fail",
                "rms_by_speed_rpm": {"3800": 1e-3, "3900": 2e-3, "4000": 1.5e-3},
                "repeats_by_speed_rpm": {"3800": 2, "3900": 2, "4000": 2},
            }
            for i in range(n)
        ]
        return {"criterion": {"threshold": 1.0}, "bearings": bearings, "summary": {}}

    small = lot_figures(lot(MAX_FIGURE_POINTS))["feature"]
    assert {t.type for t in small.data} == {"scatter"}
    assert sum(len(t.x) for t in small.data if t.mode == "markers") == MAX_FIGURE_POINTS
    big = lot_figures(lot(MAX_FIGURE_POINTS + 1))["feature"]
    boxes = [t for t in big.data if t.type == "box"]
    assert [t.name.split(" (")[0] for t in boxes] == ["to screen: pass", "to screen: fail"]
    assert sum(int(t.name.split("(")[1].rstrip(")")) for t in boxes) == MAX_FIGURE_POINTS + 1
