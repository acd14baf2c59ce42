"""Typed config and presets: ``load_config("smoke", ["ppo.learning_rate=1e-4"])``."""

from rmtl.config.load import load_config
from rmtl.config.schema import Config

__all__ = ["Config", "load_config"]
