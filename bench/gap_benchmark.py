"""Benchmark of the sim-to-real diagnosis: ``hubbeam gap-benchmark`` (same code).

Usage::

    PYTHONPATH=. .venv/bin/python bench/gap_benchmark.py [--cases 36] [--seed 0] [--labels A,B] [--out DIR] [--json FILE]

Generates cases with the plant stand-in (one hidden label each, every
vocabulary entry: the effects, ``none`` and ``unexplained``), writes their bags,
diagnoses them blind and prints the confusion matrix, the accuracy, the
median shrink on the validation bags and the time per case.
"""

import sys

from hubbeam_ros.cli import main

if __name__ == "__main__":
    sys.exit(main(["gap-benchmark", *sys.argv[1:]]))
