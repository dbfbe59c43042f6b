"""Run-directory I/O: metrics log, atomic checkpoints, plots."""
