"""The reports room: figures and the lot report, drawn from plain engine results.

- ``figures``: every Plotly figure (pages, the report and the CLI draw the same ones);
- ``aggregates``: a screened lot as groups, box statistics and medians, and its figures;
- ``table``: the per-bearing table and the report CSV;
- ``wording``: how verdicts, numbers, times and the criterion's provenance are written;
- ``templating``: the one Jinja environment (the pages share it) and ``render_report``,
  which inlines the CSS and plotly.js of ``templates/report_base.html``;
- ``html``: the self-contained HTML report, from a screening JSON (no database);
- ``service``: a stored lot's report: its screening and facts from the database;
- ``router``: ``/api/v1`` routes of the report and the CSV;
- ``period``, ``period_router``: the period report over some days (HTML or, with ``pdf``,
  PDF).

The calibration job (its route, queueing and body) is in ``app.designs``.

Nothing here imports ``app.pages``: the reports draw without the pages.
"""
