"""The command line: the parser (:mod:`.parser`) and the thin commands it calls
(:mod:`.commands`)."""

from lit_attention.cli.parser import build_parser, lightning_main, main

__all__ = ["build_parser", "lightning_main", "main"]
