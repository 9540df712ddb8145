"""Shared building blocks of every daemon and tool: channel registry, LCM helpers,
daemon template, configuration."""
