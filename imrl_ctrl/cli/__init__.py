"""Command-line entry points; each turns errors into one line and an exit code (2 = usage/config)."""
