"""The dashboard: its state and actions without widgets (controller, browse, speeds), the widgets and
tabs (dashboard, panels, treeview, rulespanel, yieldtab, labeltab, tunepanel, annotator with
annotator.js, plotlywidget), and `fruitapp app`'s Voila server with its token, Host check and kernel cap
(server).
"""
