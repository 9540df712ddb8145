"""The base station's web console (``python -m host.console``); see docs/console.md."""
