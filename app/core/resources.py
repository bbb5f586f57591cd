"""Where the service's files are: the one place that locates them (``importlib.resources``).

The repository keeps ``static/`` (CSS, JS) and ``migrations/`` (Alembic) at its top
level; the wheel carries them inside the package as ``app/static`` and
``app/migrations`` (``force-include`` in pyproject.toml). So each is looked for inside
the installed package first, then beside it, at the top of a source checkout. The
templates live in their own packages (``app/auth/templates``, ``app/pages/templates``,
``app/reports/templates``) in both cases.

Every function returns a directory or file on disk (uvicorn's static files, Jinja2's
loader and Alembic need real paths), and raises ``FileNotFoundError`` naming where it
looked when the file is not there, so an incomplete installation fails at start, not
with a 404 later.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

__all__ = ["migrations_dir", "package_dir", "plotly_js_path", "static_dir", "templates_dir"]


def package_dir(package: str) -> Path:
    """The directory of an imported package, e.g. ``package_dir("app")``.

    Parameters
    ----------
    package : str
        A dotted package name (``"app.auth"``).

    Returns
    -------
    Path
        Its directory on disk.

    Raises
    ------
    FileNotFoundError
        When the package is not installed as files on disk (e.g. inside a zip).
    """
    where = files(package)
    if not isinstance(where, Path):
        raise FileNotFoundError(
            f"package {package} is not installed as files on disk ({where}); "
            "install the wheel with pip, which unpacks it"
        )
    return where


def _bundled_dir(name: str) -> Path:
    """``app/<name>`` of an installed wheel, else ``<name>/`` at the top of the checkout."""
    app = package_dir("app")
    places = (app / name, app.parent / name)
    for place in places:
        if place.is_dir():
            return place
    raise FileNotFoundError(f"no {name}/ directory at {places[0]} nor at {places[1]}")


def static_dir() -> Path:
    """The directory of the CSS and JS files the pages and reports use (``/static``).

    Returns
    -------
    Path
        ``app/static`` of the installed wheel, or ``static/`` of the source checkout.
    """
    return _bundled_dir("static")


def migrations_dir() -> Path:
    """The Alembic script directory (``env.py``, ``versions/``).

    Returns
    -------
    Path
        ``app/migrations`` of the installed wheel, or ``migrations/`` of the checkout.
    """
    return _bundled_dir("migrations")


def templates_dir(package: str) -> Path:
    """The Jinja2 templates of one package: its ``templates/`` folder.

    Parameters
    ----------
    package : str
        The package whose templates are wanted, e.g. ``"app.pages"``.

    Returns
    -------
    Path
        ``<package>/templates``.
    """
    where = package_dir(package) / "templates"
    if not where.is_dir():
        raise FileNotFoundError(f"no templates of {package} at {where}")
    return where


def plotly_js_path() -> Path:
    """The plotly.js bundle shipped inside the plotly package (pages serve it; never a CDN).

    Returns
    -------
    Path
        ``plotly/package_data/plotly.min.js`` of the installed plotly package.
    """
    return package_dir("plotly") / "package_data" / "plotly.min.js"
