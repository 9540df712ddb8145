"""The launcher: reads a team file and supervises the processes it lists."""
