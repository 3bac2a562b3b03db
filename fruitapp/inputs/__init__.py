"""What a user hands us: frame sources (image folders, videos) with their limits, camera.json,
sequences, rows (trees.csv), datasets and their tables (ground_truth.csv, calipers.csv).

Modules: frames, datasets.
"""
