"""Command-line entry points (console scripts / ros2 run executables)."""


def help_text(doc: str | None) -> str:
    """A module docstring as --help shows it: without reStructuredText's ``double quotes``
    (the docstring keeps them for the API docs)."""
    return (doc or "").replace("``", "")
