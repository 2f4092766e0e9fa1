"""pneuctl: the command-line client. Each ``cmd_*.py`` module here adds its subcommands (see main.py)."""
