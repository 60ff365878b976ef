"""Automatic experimental modal analysis of a structure (the title's promise).

(The structure under test is ``plant.structure``.)

``run``        the automatic test: survey, identification, tuned dwells;
``report``     the Markdown/PNG report of a run.
"""
