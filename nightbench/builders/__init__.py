"""Builders that turn raw logs into benchmark datasets: one subpackage per source (``robotcar/``, ``nuscenes/``),
each implementing the written Builder protocol (``contract.py``: plan -> jobs -> work(job) -> finish -> summary,
driven by ``run_build``), over the shared frame runner (``runner.py``: local processes or Dask), the output
directory's lock, resume record and finishing order (``session.py``) and the GT statistics report
(``gt_report.py``)."""
