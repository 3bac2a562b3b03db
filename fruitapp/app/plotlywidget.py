"""Plotly FigureWidgets whose script a page loads once, not once per chart.

Plotly's FigureWidget (an anywidget since plotly 6) sends its whole 5 MB JavaScript bundle with every
chart, and the browser evaluates each copy on its own: the dashboard's dozen charts made a page take
about 30 s to draw on two cores (docs/BENCHMARKS.md, "Page loads"). Under ``fruitapp app`` the server serves the bundle as a file
(:func:`serve_bundle`), and each chart's script is a few lines that import it from there: the
browser fetches and evaluates it once per page. Elsewhere (a notebook in JupyterLab, nbval) the
charts are plain FigureWidgets.
"""

from __future__ import annotations

import functools
import os
import shutil
from pathlib import Path
from typing import Any

BUNDLE_ENV = "FRUITAPP_PLOTLY_BUNDLE"
"""The bundle's URL path under the page's base URL, set by :func:`serve_bundle` for the kernels."""

LOADER = """\
const config = document.getElementById("jupyter-config-data");
const base = ((config && JSON.parse(config.textContent).baseUrl) || "/").replace(/\\/?$/, "/");
const bundle = await import(new URL(base + "{path}", window.location.href).href);
export default bundle.default;
"""
"""A chart's script: the served bundle, imported by its absolute URL (a chart's script runs from a
blob: URL, against which a relative one would not resolve); the browser's module map evaluates one
URL once."""


def serve_bundle(jupyter_root: Path) -> dict[str, str]:
    """Put plotly's widget bundle where Voila's ``/voila/static/`` finds it (the ``fruitapp``
    template's static folder under ``jupyter_root``, a folder to add to JUPYTER_PATH); returns the
    environment that tells the kernels to load it from there. Nothing when plotly has no bundle."""
    import plotly  # lazy: plotly is slow to import

    source = Path(plotly.__file__).parent / "package_data" / "widgetbundle.js"
    if not source.is_file():
        return {}
    name = f"plotly-widget-{plotly.__version__}.js"  # a new plotly never meets a cached old bundle
    static = Path(jupyter_root) / "voila" / "templates" / "fruitapp" / "static"
    static.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source, static / name)
    return {BUNDLE_ENV: f"voila/static/{name}"}


@functools.cache
def _loading_class(path: str) -> type:
    import plotly.graph_objects as go  # lazy: plotly is slow to import

    class SharedBundleFigureWidget(go.FigureWidget):
        _esm = LOADER.replace("{path}", path)

    return SharedBundleFigureWidget


def figure_widget(figure: Any = None) -> Any:
    """A FigureWidget of ``figure`` (empty for None) that loads the served bundle when there is one."""
    import plotly.graph_objects as go  # lazy: plotly is slow to import

    path = os.environ.get(BUNDLE_ENV)
    widget_class = _loading_class(path) if path else go.FigureWidget
    return widget_class(figure) if figure is not None else widget_class()
