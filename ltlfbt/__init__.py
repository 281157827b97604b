"""The ``ltlfbt`` command: one entry point over every floor of the project."""
