"""Sweeps of rmtl runs on Ray Tune (``rmtl sweep``)."""
