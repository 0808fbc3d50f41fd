"""The paper's protocol end to end: ``python -m uav_tl.reproduce preset=quick``.

:mod:`~uav_tl.reproduce.protocol` runs (and resumes) the stages, :mod:`~uav_tl.reproduce.collect`
gathers the runs into one summary, :mod:`~uav_tl.reproduce.tables`,
:mod:`~uav_tl.reproduce.figures` and :mod:`~uav_tl.reproduce.report` turn it into the report.
"""
