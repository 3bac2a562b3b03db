"""The dashboard: its state and actions without widgets (controller, browse, speeds, memory: what the
user set, kept for the next visit), the widgets and
tabs (dashboard, panels, treeview, rulespanel, yieldtab, labeltab, tunepanel, annotator with
annotator.js, plotlywidget), and `fruitapp app`'s Voila server with its token, request checks and
kernel cap (server), which passes the kernels' 3D maps on through its own port (mapproxy).

Modules: controller, memory, browse, speeds, dashboard, panels, treeview, rulespanel, yieldtab, labeltab, tunepanel, annotator, plotlywidget, server, mapproxy.
"""

from __future__ import annotations

from ..core.face import public_face

__all__, __getattr__ = public_face(__name__, {
    "browse": ("DEVICE_ENV",),
    "dashboard": ("Dashboard", "build_dashboard"),
    "server": ("serve",),
})
