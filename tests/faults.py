"""Fault injection for the batch tests: a Dask task that kills its worker process once.

Lives in the tests, not in the package: the test registers this module with cloudpickle by value,
so Dask's worker processes (which cannot import the tests folder) receive the function itself.
"""

from __future__ import annotations

import os

from fruitapp.run.batch import run_one_tree


def die_once_on(kill_tree: str, marker: str, dataset_root: str, tree: str, run_path: str, config_json: str) -> str:
    """``run_one_tree``, except that the first worker to start ``kill_tree`` creates ``marker`` and
    dies at once (``os._exit``, like an out-of-memory kill)."""
    if tree == kill_tree:
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            pass
        else:
            os.close(fd)
            os._exit(1)
    return run_one_tree(dataset_root, tree, run_path, config_json)
