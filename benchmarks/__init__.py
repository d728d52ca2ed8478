# The benchmark suite: a package beside teleop_gym, run from the repository root.
"""Benchmarks of teleop_gym: the paper's reproduction and the speed and robustness reports.

Run from the repository root, as modules (no module edits the import path; the checkout's
``teleop_gym`` is found because ``python -m`` puts the working directory first)::

    python -m benchmarks.paper [--quick] [--workers N] [--seeds K] [--out DIR]  # everything
    python -m benchmarks.sweep | .scaling | .cross_backend [same options]       # one stage
    python -m benchmarks.robustness [--quick]
    python -m benchmarks.bench_env | .bench_plant | .bench_channel | .bench_controllers

Layout (imports point down only; ``tests/test_layout.py`` checks there is no cycle):

* :mod:`benchmarks.report`, :mod:`benchmarks._common`: row files and tables; plays, the
  process pool, figures;
* :mod:`benchmarks.sweep`, :mod:`benchmarks.scaling`, :mod:`benchmarks.cross_backend`,
  :mod:`benchmarks.stats`, :mod:`benchmarks.clips`: the stages' plans, rows and outputs;
* :mod:`benchmarks.paper`: the paper cases and claims and the tables they publish;
* :mod:`benchmarks.run`: the command line (``main``) and the stage registry (``STAGES``),
  the only module that imports every stage; ``python -m benchmarks.paper`` runs it, and a
  stage module run as a program hands its stage to ``run.main`` from its ``__main__``
  block, which never runs when the module is imported (no stage imports ``run``).

Importing the package imports nothing else.
"""
