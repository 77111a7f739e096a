"""
The benchmark's library: each section's measurements, the runner, the report's keys.

:mod:`.runner` runs the sections and builds the table; the command is
``python -m skobj_ros bench`` (:mod:`skobj_ros.tools.bench`).  Never part of
the test suite.
"""
