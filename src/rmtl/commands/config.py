"""``rmtl config``: print a resolved config."""

from __future__ import annotations

from rmtl.commands._args import add_config_args


def add_parser(sub) -> None:
    p = sub.add_parser(
        "config",
        help="print a resolved config",
        description="Print a preset after --set overrides, as YAML; with --docs, every key with "
        "its value and what it means.",
    )
    add_config_args(p)
    p.add_argument(
        "--docs", action="store_true", help="one line per key: key = value  # documentation"
    )


def run(args) -> int:
    from rmtl.config.load import config_docs, dump_config, load_config

    cfg = load_config(args.config, args.overrides)
    print(config_docs(cfg) if args.docs else dump_config(cfg), end="")
    return 0
