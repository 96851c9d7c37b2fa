"""Design-space sweeps and gain tuning, on Dask distributed (docs/derivation.md §16).

A layer on top of the public API (:func:`pamcert.certify`), used by ``pamcert sweep`` and
``pamcert tune``:

- :mod:`pamcert.sweep.spec`: the sweep file (base design, axes, filters);
- :mod:`pamcert.sweep.points`: axes → override dicts → validated designs;
- :mod:`pamcert.sweep.evaluate`: the worker function, one point → one flat row;
- :mod:`pamcert.sweep.engine`: execution on Dask (LocalCluster or a scheduler), Parquet
  persistence chunk by chunk, resume by point hash;
- :mod:`pamcert.sweep.driver`: a sweep file → the engine → the dataset;
- :mod:`pamcert.sweep.report`: ``DIR/sweep.html``;
- :mod:`pamcert.sweep.tune`: coarse sweep + local refinement inside the certified region.

Importing this package imports none of them (Dask and pyarrow load only when a sweep runs).
"""

__all__: list[str] = []
