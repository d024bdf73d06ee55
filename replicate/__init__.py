"""The command line: `replicate list | PAPER | report | nightly | doctor | bench` (docs/DESIGN.md)."""
