"""Synthetic inputs for tests and benchmarks, kept out of the production modules.

* :mod:`ftcbf_mj.testing.qp`: random instances of QP (11) (``random_qp_batch``) and the
  fallback problem written as a QP (``fallback_problem``), for checking the solvers against
  each other.
* :mod:`ftcbf_mj.testing.runs`: synthetic runs (``synthetic_run``) for the recording tests.
"""
