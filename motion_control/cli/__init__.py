"""Command-line entry points (console scripts / ros2 run executables)."""
