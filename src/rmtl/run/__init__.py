"""Run machinery shared by training and evaluation: building a run from its config, checkpoints,
the run-directory lock. Neither ``rmtl.train`` nor ``rmtl.eval`` is imported from here."""
