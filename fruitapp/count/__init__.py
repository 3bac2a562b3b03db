"""From tracks and landmarks to fruit counts: the correction by size, depth and duplicates
(correct), one tree's count (counting), a row's fruit to its trees (rows), size in mm and yield in kg
(harvest), and the rules fitted to ground truth (fit).

Modules: correct, counting, rows, harvest, fit.
"""
