"""Studies above both engines: the continuum twin of a run (:mod:`granflow.study.twin`), the
calibration of the steady law and of a closure on run stores (:mod:`granflow.study.calibrate`)
and their command line (:mod:`granflow.study.cli`, ``granflow calibrate``).

Nothing in an engine imports this package.
"""
