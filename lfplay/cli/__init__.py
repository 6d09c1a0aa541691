from lfplay.cli.app import main

__all__ = ["main"]
