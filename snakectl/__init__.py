"""snakectl — the command line and configuration edge of the snake robot project.

This package is the front door only: it parses arguments, loads configuration files
(command line, then environment, then the default file — in that order) and hands typed,
frozen objects to the library packages (``gaits``, ``planner``, ``drivers``, ``sim``,
``firmware_host``), which never open a file themselves.
"""

__version__ = "0.1.0"
