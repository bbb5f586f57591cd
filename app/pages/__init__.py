"""The dashboard room: server-rendered pages that only read.

``router`` checks who asks and renders a template; ``service`` (lots, a lot, upload),
``bearing`` and ``design`` gather what each page shows; ``_parts`` holds what several
pages show alike; ``schemas`` the JSON the pages fetch. Figures come from
``app.reports.figures``; every write goes through the REST API.
"""
