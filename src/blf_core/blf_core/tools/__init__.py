"""The command-line tools over one run: ``blf-run``, ``blf-check``, ``blf-report``, ``blf-compare``.

cli      blf-run, blf-check: arguments, exit codes, the summary lines
report   blf-report: figures and report.md of a run record
compare  blf-compare: the paper's method against the baselines

May import engine and every layer below; not studies.
"""
