"""The data model and its plumbing, imported by every other layer: errors, progress events, the
configuration (one frozen dataclass per stage, the presets), the typed data that flows between the
stages, and files written whole or not at all.

Modules: errors, printable (the one rule for showing outside text), progress, config, types, atomic.
"""
