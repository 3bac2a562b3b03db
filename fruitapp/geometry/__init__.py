"""Geometry shared by the steps and the measures: boxes and their overlap.

Modules: boxes.
"""
