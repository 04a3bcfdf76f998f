"""Speed benchmarks: each compares the project's code with a baseline run beside it.

Run all with ``python -m benchmarks``, or one with ``python -m benchmarks raycast``.
Results print as a table and are written as JSON under ``benchmarks/results/``.
"""
