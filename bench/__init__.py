"""fruitapp's benchmarks as one suite, run from the repository root: ``python -m bench list`` lists
them, ``python -m bench NAME`` runs one and records its result in docs/benchmarks/NAME.md,
``python -m bench docs`` assembles docs/BENCHMARKS.md from those files, ``make bench`` runs them all.
Shared helpers live in ``bench.common``; the registry and the runner in ``bench.suite``."""
