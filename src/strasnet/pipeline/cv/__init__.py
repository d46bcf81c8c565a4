"""Leave-one-day-out cross-validation (paper, section V): `strasnet cv data=invivo data.root=DIR`.

- :mod:`~strasnet.pipeline.cv.launch`: `strasnet cv` reads the days of the dataset and builds the
  Hydra command line of a multirun of ``stage=cv_fold`` with ``data.fold=<day>`` for every day,
  one job (and run folder ``<multirun>/day_<d>/``) per fold, so a launcher
  (``hydra/launcher=slurm``) can run the folds in parallel;
- :mod:`~strasnet.pipeline.cv.fold`: one fold job trains and tests its stages in this process
  with :func:`strasnet.hydra_app.run_stage`, each in a sub-folder;
- :mod:`~strasnet.pipeline.cv.summary`: when every fold has returned, the Hydra callback
  ``CVSummary`` (``conf/hydra/default.yaml``) writes cv.json and cv.md into the multirun folder:
  per-day and mean values per method and instrument, laid out like Table III.
"""
