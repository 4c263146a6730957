"""Benchmark of the sim-to-real diagnosis: ``hubbeam gap-benchmark`` (same code).

Usage::

    PYTHONPATH=. .venv/bin/python bench/gap_benchmark.py [--cases 51] [--seed 0 | --held-out] [--labels A,B] [--out DIR] [--json FILE]

Generates cases (three per label by default: every vocabulary entry, the
two-effect labels and the independent generators, e.g. the Rayleigh-Ritz plant
of ``examples/``), writes their bags, diagnoses them blind and prints the
confusion matrix, the accuracy, the median shrink on the validation bags, the
95 % interval coverage per parameter and the time per case. ``--held-out``
runs the seeds fixed in ``hubbeam_ros/gap/benchmark.py`` (``HELD_OUT_SEED``),
never used while the method was developed; the default seeds 0-50 were.
"""

import sys

from hubbeam_ros.cli import main

if __name__ == "__main__":
    sys.exit(main(["gap-benchmark", *sys.argv[1:]]))
