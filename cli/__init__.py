"""The command line: every `app.py` sub-command's argparse definition and handler, one module
per command group; nothing below this package imports it."""
