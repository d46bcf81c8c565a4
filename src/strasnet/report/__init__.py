"""Figures next to results (`strasnet report DIR`), drawn with matplotlib's Agg canvas.

- :mod:`strasnet.report.canvas`: the fixed sizes, the colours of the methods, saving;
- :mod:`strasnet.report.per_frame`: reading a test run's per_frame.csv, choosing frames to show;
- :mod:`strasnet.report.boxplots`: ``errors.png`` and ``iou.png`` of a test run;
- :mod:`strasnet.report.qualitative`: ``qualitative.png`` (the paper's Fig. 5) of a checkpoint;
- :mod:`strasnet.report.multirun`: ``sweep.png`` and ``cv_iou.png`` of a multirun summary;
- :mod:`strasnet.report.write`: every figure of a test run folder (``write_report``).

Writing a multirun's summary (cv.json, sweep.json) is the pipeline's, which then draws it here.
"""
