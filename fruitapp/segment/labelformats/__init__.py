"""The label formats users have, one module each, all read into one form (shapes.FruitLabels: boxes,
ellipses, polygons or a mask, in image pixels), as supervision keeps one module per dataset format.
``segment.labels`` is the one reader that pairs images with their labels in any of them.

Modules: shapes, yolo, svg, masks, coco.
"""
