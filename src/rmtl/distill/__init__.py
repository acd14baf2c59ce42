"""``rmtl distill``: a small student image encoder trained from a teacher VLM (docs/distill.md)."""
