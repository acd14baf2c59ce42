"""Argument pieces several commands share."""

from __future__ import annotations

import argparse


def add_set(p: argparse.ArgumentParser, flag: str, dest: str, help: str) -> None:
    """A repeatable ``KEY=VALUE`` config override option."""
    p.add_argument(flag, dest=dest, action="append", default=[], metavar="KEY=VALUE", help=help)


def add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "config",
        nargs="?",
        default="smoke",
        help="preset name (smoke, oracle, paper/stage1_rmtl, ...) or a YAML path",
    )
    add_set(
        p,
        "--set",
        "overrides",
        "override a config value, e.g. --set ppo.learning_rate=1e-4 (repeatable)",
    )


def shipped_sweeps() -> list[str]:
    from rmtl.config.load import CONFIG_DIR

    return sorted(p.stem for p in (CONFIG_DIR / "sweeps").glob("*.yaml"))
