"""Benchmarks of splitcbf-env against baselines, side by side in one run.

``python -m benchmarks.run`` (from the repository root) prints a table and writes
``benchmarks/results.json``; ``--quick`` is a small smoke run. Modules: :mod:`.qp` (filter QPs),
:mod:`.envs` (env-steps/s), :mod:`.scaling` (robots per env, against
:mod:`.robotarium_baseline`), :mod:`.memory` (peak memory).
"""
