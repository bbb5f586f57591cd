"""The reports room: figures and the lot report, drawn from plain engine results.

- ``figures``: every Plotly figure (pages, the report and the CLI draw the same ones);
- ``aggregates``: a screened lot as groups, box statistics and medians, and its figures;
- ``table``: the per-bearing table and the results CSV;
- ``wording``: how verdicts, numbers, times and the criterion's provenance are written;
- ``html``: the self-contained HTML report, from a screening JSON (no database);
- ``service``: a stored lot's report: its screening and facts from the database;
- ``router``: ``/api/v1`` routes of the report and the CSV.

The calibration job (its route, queueing and body) is in ``app.designs``.

Nothing here imports ``app.pages``: the reports draw without the pages.
"""
